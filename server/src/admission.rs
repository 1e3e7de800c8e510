//! Frame admission: which frames, agents and targets of an [`AgentFrame`] the server accepts.
//!
//! A frame is refused whole when its header cannot be trusted (counts over capacity, an unknown
//! target mode, time not moving forward). Otherwise bad agents are dropped one by one (NaN or
//! infinite values, an unknown kind byte, every copy of a duplicated id) and the rest of the frame
//! is served. Requested targets that are not among the accepted agents are skipped.

use cogtraj_proto::metrics::Counters;
use cogtraj_proto::{AGENT_CAPACITY, AgentFrame, AgentState, TargetSelection};

/// Why a whole frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameRejection {
    /// `agent_count` or `target_count` exceeds [`AGENT_CAPACITY`].
    #[error("frame declares {agents} agents and {targets} targets; the capacity is {AGENT_CAPACITY}")]
    OverCapacity {
        /// Declared agent count.
        agents: u32,
        /// Declared target count.
        targets: u32,
    },
    /// `target_mode` is neither 0 (all) nor 1 (listed).
    #[error("frame has unknown target mode {0}")]
    BadTargetMode(u32),
    /// The timestamp is not after the stream's previous accepted frame.
    #[error("frame time {got_ns} ns is not after the stream's previous frame at {previous_ns} ns")]
    TimeBackwards {
        /// Timestamp of the previous accepted frame.
        previous_ns: u64,
        /// Timestamp of this frame.
        got_ns: u64,
    },
    /// The server already serves its maximum number of streams.
    #[error("stream limit of {0} reached")]
    TooManyStreams(usize),
}

impl FrameRejection {
    /// Adds this rejection to the counters.
    pub fn count(&self, counters: &mut Counters) {
        match self {
            Self::OverCapacity { .. } => counters.frames_over_capacity += 1,
            Self::BadTargetMode(_) => counters.frames_bad_target_mode += 1,
            Self::TimeBackwards { .. } => counters.frames_time_backwards += 1,
            Self::TooManyStreams(_) => counters.frames_too_many_streams += 1,
        }
    }
}

/// What admission dropped from a frame it accepted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Dropped {
    /// Agents with a NaN or infinite value.
    pub non_finite: u32,
    /// Agents whose id appeared more than once (all copies).
    pub duplicate_id: u32,
    /// Agents with an unknown kind byte.
    pub unknown_kind: u32,
    /// Requested targets that are not accepted agents.
    pub unknown_targets: u32,
    /// Requested targets listed more than once (the repeats).
    pub repeated_targets: u32,
}

impl Dropped {
    /// Whether nothing was dropped.
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// Adds these drops to the counters.
    pub fn count(&self, counters: &mut Counters) {
        counters.agents_non_finite += u64::from(self.non_finite);
        counters.agents_duplicate_id += u64::from(self.duplicate_id);
        counters.agents_unknown_kind += u64::from(self.unknown_kind);
        counters.targets_unknown += u64::from(self.unknown_targets);
        counters.targets_repeated += u64::from(self.repeated_targets);
    }
}

/// Checks frames and keeps the accepted agents and targets of the last one, reusing its buffers
/// from frame to frame (no allocation after the first frames).
#[derive(Debug, Default)]
pub struct Admission {
    /// (id, index in the frame) of the agents that passed the per-agent checks, sorted by id.
    by_id: Vec<(u32, u16)>,
    agents: Vec<AgentState>,
    targets: Vec<u32>,
}

impl Admission {
    /// An admission with buffers for a full frame.
    pub fn new() -> Self {
        Self {
            by_id: Vec::with_capacity(AGENT_CAPACITY),
            agents: Vec::with_capacity(AGENT_CAPACITY),
            targets: Vec::with_capacity(AGENT_CAPACITY),
        }
    }

    /// Checks `frame` against the stream's previous frame time. On success the accepted agents
    /// and targets are in [`Admission::agents`] and [`Admission::targets`].
    ///
    /// # Errors
    /// A [`FrameRejection`] when the frame is refused whole.
    pub fn check(&mut self, frame: &AgentFrame, previous_ns: Option<u64>) -> Result<Dropped, FrameRejection> {
        self.by_id.clear();
        self.agents.clear();
        self.targets.clear();
        let over = || FrameRejection::OverCapacity { agents: frame.agent_count, targets: frame.target_count };
        let agents = frame.agents().ok_or_else(over)?;
        let selection = match frame.targets() {
            Some(selection) => selection,
            None if frame.target_mode > AgentFrame::TARGETS_LISTED => {
                return Err(FrameRejection::BadTargetMode(frame.target_mode));
            }
            None => return Err(over()),
        };
        if let Some(previous_ns) = previous_ns.filter(|&p| frame.timestamp_ns <= p) {
            return Err(FrameRejection::TimeBackwards { previous_ns, got_ns: frame.timestamp_ns });
        }

        let mut dropped = Dropped::default();
        for (index, agent) in agents.iter().enumerate() {
            if agent.first_non_finite().is_some() {
                dropped.non_finite += 1;
            } else if agent.agent_kind().is_err() {
                dropped.unknown_kind += 1;
            } else {
                // Index fits: a frame holds at most AGENT_CAPACITY (256) agents.
                self.by_id.push((agent.id, index as u16));
            }
        }
        self.by_id.sort_unstable();
        self.drop_duplicates(&mut dropped);
        // Keep the accepted agents in frame order, so the scene sees them as perception sent them.
        let mut in_frame = [false; AGENT_CAPACITY];
        for &(_, index) in &self.by_id {
            in_frame[usize::from(index)] = true;
        }
        self.agents.extend(agents.iter().zip(in_frame).filter(|(_, keep)| *keep).map(|(a, _)| *a));

        match selection {
            TargetSelection::All => self.targets.extend(self.agents.iter().map(|a| a.id)),
            TargetSelection::Ids(ids) => {
                for &id in ids {
                    if self.by_id.binary_search_by_key(&id, |&(i, _)| i).is_err() {
                        dropped.unknown_targets += 1;
                    } else if self.targets.contains(&id) {
                        dropped.repeated_targets += 1;
                    } else {
                        self.targets.push(id);
                    }
                }
            }
        }
        Ok(dropped)
    }

    /// Removes every entry whose id occurs more than once in the sorted `by_id`.
    fn drop_duplicates(&mut self, dropped: &mut Dropped) {
        let before = self.by_id.len();
        let mut write = 0;
        let mut read = 0;
        while read < before {
            let id = self.by_id[read].0;
            let run = self.by_id[read..].iter().take_while(|(i, _)| *i == id).count();
            if run == 1 {
                self.by_id[write] = self.by_id[read];
                write += 1;
            }
            read += run;
        }
        self.by_id.truncate(write);
        dropped.duplicate_id += (before - write) as u32;
    }

    /// The accepted agents of the last checked frame, in frame order.
    pub fn agents(&self) -> &[AgentState] {
        &self.agents
    }

    /// The accepted targets of the last checked frame, in the order requested.
    pub fn targets(&self) -> &[u32] {
        &self.targets
    }
}
