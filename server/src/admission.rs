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
    /// The timestamp is further ahead of the server's clock than [`MAX_AHEAD_NS`] (perception
    /// shares the machine's clock, so this is a clock glitch or a foreign sender).
    #[error("frame time {got_ns} ns is {ahead_ms} ms ahead of the server's clock")]
    ClockAhead {
        /// Timestamp of this frame.
        got_ns: u64,
        /// How far ahead, milliseconds.
        ahead_ms: u64,
    },
}

/// The furthest a frame's timestamp may be ahead of the server's clock: 5 s, nanoseconds.
/// (Behind is allowed without limit: recordings are replayed with their own past times.)
pub const MAX_AHEAD_NS: u64 = 5_000_000_000;

impl FrameRejection {
    /// Adds this rejection to the counters.
    pub fn count(&self, counters: &mut Counters) {
        match self {
            Self::OverCapacity { .. } => counters.frames_over_capacity += 1,
            Self::BadTargetMode(_) => counters.frames_bad_target_mode += 1,
            Self::TimeBackwards { .. } => counters.frames_time_backwards += 1,
            Self::TooManyStreams(_) => counters.frames_too_many_streams += 1,
            Self::ClockAhead { .. } => counters.frames_clock_ahead += 1,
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
        let ahead_ns = frame.timestamp_ns.saturating_sub(cogtraj_proto::now_ns());
        if ahead_ns > MAX_AHEAD_NS {
            return Err(FrameRejection::ClockAhead { got_ns: frame.timestamp_ns, ahead_ms: ahead_ns / 1_000_000 });
        }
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
                // Whether each accepted agent (by its position in `by_id`) is already a target.
                let mut taken = [false; AGENT_CAPACITY];
                for &id in ids {
                    match self.by_id.binary_search_by_key(&id, |&(i, _)| i) {
                        Err(_) => dropped.unknown_targets += 1,
                        Ok(at) if taken[at] => dropped.repeated_targets += 1,
                        Ok(at) => {
                            taken[at] = true;
                            self.targets.push(id);
                        }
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

#[cfg(test)]
mod tests {
    use super::*;
    use cogtraj_proto::AgentKind;

    fn frame(ids: &[u32], timestamp_ns: u64) -> AgentFrame {
        let mut f = AgentFrame { timestamp_ns, ..AgentFrame::default() };
        for &id in ids {
            f.push(AgentState::new(id, AgentKind::Human).with_position(id as f32, 0.0)).unwrap();
        }
        f
    }

    fn accepted_ids(a: &Admission) -> Vec<u32> {
        a.agents().iter().map(|s| s.id).collect()
    }

    #[test]
    fn a_clean_frame_passes_whole_in_frame_order() {
        let mut a = Admission::new();
        let dropped = a.check(&frame(&[5, 1, 3], 10), Some(9)).unwrap();
        assert!(dropped.is_empty());
        assert_eq!(accepted_ids(&a), [5, 1, 3]);
        assert_eq!(a.targets(), [5, 1, 3]);
    }

    #[test]
    fn non_finite_and_unknown_kind_agents_are_dropped_alone() {
        let mut f = frame(&[1, 2, 3, 4], 10);
        f.agents[1].a_s = f32::NAN;
        f.agents[2].kind = 200;
        let mut a = Admission::new();
        let dropped = a.check(&f, None).unwrap();
        assert_eq!(dropped, Dropped { non_finite: 1, unknown_kind: 1, ..Dropped::default() });
        assert_eq!(accepted_ids(&a), [1, 4]);
    }

    #[test]
    fn every_copy_of_a_duplicated_id_is_dropped() {
        let mut a = Admission::new();
        let dropped = a.check(&frame(&[7, 2, 7, 9, 7], 10), None).unwrap();
        assert_eq!(dropped.duplicate_id, 3);
        assert_eq!(accepted_ids(&a), [2, 9]);
    }

    #[test]
    fn time_that_does_not_move_forward_refuses_the_frame() {
        let mut a = Admission::new();
        for ts in [9, 10] {
            let err = a.check(&frame(&[1], ts), Some(10)).unwrap_err();
            assert_eq!(err, FrameRejection::TimeBackwards { previous_ns: 10, got_ns: ts });
        }
    }

    #[test]
    fn counts_over_capacity_refuse_the_frame() {
        let mut f = frame(&[1], 10);
        f.agent_count = 257;
        assert!(matches!(Admission::new().check(&f, None), Err(FrameRejection::OverCapacity { agents: 257, .. })));
        let mut f = frame(&[1], 10);
        f.target_mode = AgentFrame::TARGETS_LISTED;
        f.target_count = 1000;
        assert!(matches!(Admission::new().check(&f, None), Err(FrameRejection::OverCapacity { targets: 1000, .. })));
    }

    #[test]
    fn an_unknown_target_mode_refuses_the_frame() {
        let mut f = frame(&[1], 10);
        f.target_mode = 2;
        assert_eq!(Admission::new().check(&f, None), Err(FrameRejection::BadTargetMode(2)));
    }

    #[test]
    fn listed_targets_skip_unknown_dropped_and_repeated_ids() {
        let mut f = frame(&[1, 2, 3], 10);
        f.agents[2].s = f32::INFINITY;
        f.select_targets(&[3, 2, 42, 2, 1]).unwrap();
        let mut a = Admission::new();
        let dropped = a.check(&f, None).unwrap();
        // 3 was dropped as non-finite, so it is unknown as a target, like 42.
        assert_eq!(dropped, Dropped { non_finite: 1, unknown_targets: 2, repeated_targets: 1, ..Dropped::default() });
        assert_eq!(a.targets(), [2, 1]);
    }

    #[test]
    fn a_full_frame_of_distinct_agents_passes() {
        let ids: Vec<u32> = (0..AGENT_CAPACITY as u32).rev().collect();
        let mut a = Admission::new();
        assert!(a.check(&frame(&ids, 1), None).unwrap().is_empty());
        assert_eq!(a.agents().len(), AGENT_CAPACITY);
    }
}
