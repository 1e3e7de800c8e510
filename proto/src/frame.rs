//! One perception snapshot: [`AgentFrame`].

use iceoryx2::prelude::{PlacementDefault, ZeroCopySend};

use crate::AgentState;

/// How many agents one [`AgentFrame`] holds at most.
pub const AGENT_CAPACITY: usize = 256;

/// Which agents of a frame the server should predict, as stored in [`AgentFrame::target_mode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TargetSelection<'a> {
    /// Every agent of the frame.
    All,
    /// Only the agents with these ids.
    Ids(&'a [u32]),
}

/// A frame has no room for another agent or target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("an agent frame holds at most {AGENT_CAPACITY} agents and {AGENT_CAPACITY} targets")]
pub struct CapacityExceeded;

/// All agents perceived at one instant, with the targets to predict.
///
/// Fixed size (12,320 bytes), `#[repr(C)]`, so it can be loaned from shared memory and written in
/// place. Counts are plain fields: a buggy or foreign writer can put any number there, so readers
/// use the checked views [`AgentFrame::agents`] and [`AgentFrame::targets`], and the server
/// refuses frames whose counts exceed [`AGENT_CAPACITY`].
#[derive(Debug, Clone, Copy, ZeroCopySend, PlacementDefault)]
#[type_name("cogtraj::AgentFrame/v1")]
#[repr(C)]
pub struct AgentFrame {
    /// Which perception stream (camera rig, vehicle, replay) the frame belongs to; the server keeps
    /// a separate scene per stream.
    pub stream_id: u32,
    /// How many entries of `agents` are valid.
    pub agent_count: u32,
    /// Frame counter of the stream, increasing by one per frame sent.
    pub sequence: u64,
    /// When the states were measured: nanoseconds since the UNIX epoch ([`crate::now_ns`]).
    pub timestamp_ns: u64,
    /// 0: predict every agent; 1: predict the ids in `targets`.
    pub target_mode: u32,
    /// How many entries of `targets` are valid when `target_mode` is 1.
    pub target_count: u32,
    /// Ids of the agents to predict when `target_mode` is 1.
    pub targets: [u32; AGENT_CAPACITY],
    /// The agent states; the first `agent_count` are valid.
    pub agents: [AgentState; AGENT_CAPACITY],
}

impl Default for AgentFrame {
    fn default() -> Self {
        Self {
            stream_id: 0,
            agent_count: 0,
            sequence: 0,
            timestamp_ns: 0,
            target_mode: 0,
            target_count: 0,
            targets: [0; AGENT_CAPACITY],
            agents: [AgentState::default(); AGENT_CAPACITY],
        }
    }
}

impl AgentFrame {
    /// `target_mode` value for "predict every agent".
    pub const TARGETS_ALL: u32 = 0;
    /// `target_mode` value for "predict the listed ids".
    pub const TARGETS_LISTED: u32 = 1;

    /// Empties the frame (agents and targets) and selects every agent as a target, keeping the
    /// stream id, sequence number and timestamp.
    pub fn clear(&mut self) {
        self.agent_count = 0;
        self.target_mode = Self::TARGETS_ALL;
        self.target_count = 0;
    }

    /// Appends an agent.
    ///
    /// # Errors
    /// [`CapacityExceeded`] when the frame already holds [`AGENT_CAPACITY`] agents.
    pub fn push(&mut self, agent: AgentState) -> Result<(), CapacityExceeded> {
        let slot = self.agents.get_mut(self.agent_count as usize).ok_or(CapacityExceeded)?;
        *slot = agent;
        self.agent_count += 1;
        Ok(())
    }

    /// Asks the server to predict only these agents.
    ///
    /// # Errors
    /// [`CapacityExceeded`] when more than [`AGENT_CAPACITY`] ids are given.
    pub fn select_targets(&mut self, ids: &[u32]) -> Result<(), CapacityExceeded> {
        let slots = self.targets.get_mut(..ids.len()).ok_or(CapacityExceeded)?;
        slots.copy_from_slice(ids);
        self.target_mode = Self::TARGETS_LISTED;
        self.target_count = ids.len() as u32;
        Ok(())
    }

    /// The valid agents, or `None` when `agent_count` exceeds the capacity.
    pub fn agents(&self) -> Option<&[AgentState]> {
        self.agents.get(..self.agent_count as usize)
    }

    /// The target selection, or `None` when the mode is unknown or `target_count` exceeds the
    /// capacity.
    pub fn targets(&self) -> Option<TargetSelection<'_>> {
        match self.target_mode {
            Self::TARGETS_ALL => Some(TargetSelection::All),
            Self::TARGETS_LISTED => self.targets.get(..self.target_count as usize).map(TargetSelection::Ids),
            _ => None,
        }
    }
}
