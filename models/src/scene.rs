//! [`Scene`]: the recent states of every agent of one perception stream.

use std::collections::{HashMap, VecDeque};

use cogtraj_proto::AgentState;

/// An agent state with the time it was measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedState {
    /// Measurement time, nanoseconds since the UNIX epoch.
    pub timestamp_ns: u64,
    /// The state.
    pub state: AgentState,
}

/// One agent's most recent states, oldest first, at most the scene's history length.
#[derive(Debug, Clone)]
pub struct AgentTrack {
    states: VecDeque<TimedState>,
}

impl AgentTrack {
    fn new(capacity: usize) -> Self {
        Self { states: VecDeque::with_capacity(capacity) }
    }

    fn push(&mut self, state: TimedState, capacity: usize) {
        if self.states.len() == capacity {
            self.states.pop_front();
        }
        self.states.push_back(state);
    }

    /// The newest state.
    pub fn latest(&self) -> &TimedState {
        // A track is created with its first state and never emptied.
        self.states.back().expect("a track always holds at least one state")
    }

    /// When the agent was last seen, nanoseconds since the UNIX epoch.
    pub fn last_seen_ns(&self) -> u64 {
        self.latest().timestamp_ns
    }

    /// All kept states, oldest first.
    pub fn states(&self) -> impl ExactSizeIterator<Item = &TimedState> + DoubleEndedIterator {
        self.states.iter()
    }

    /// How many states are kept.
    pub fn len(&self) -> usize {
        self.states.len()
    }

    /// Always false: a track exists only with at least one state.
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// The recent history of every agent of one stream, with eviction of agents no longer seen.
#[derive(Debug, Clone)]
pub struct Scene {
    history_len: usize,
    tracks: HashMap<u32, AgentTrack>,
    latest_ns: Option<u64>,
}

impl Scene {
    /// An empty scene keeping at most `history_len` states per agent (at least 1).
    pub fn new(history_len: usize) -> Self {
        Self { history_len: history_len.max(1), tracks: HashMap::new(), latest_ns: None }
    }

    /// Records the states of one frame measured at `timestamp_ns`. The caller has validated them
    /// (finite values, unique ids, time moving forward).
    pub fn observe<'a>(&mut self, timestamp_ns: u64, agents: impl IntoIterator<Item = &'a AgentState>) {
        for state in agents {
            let capacity = self.history_len;
            self.tracks
                .entry(state.id)
                .or_insert_with(|| AgentTrack::new(capacity))
                .push(TimedState { timestamp_ns, state: *state }, capacity);
        }
        self.latest_ns = Some(timestamp_ns);
    }

    /// Drops every agent last seen more than `max_age_ns` before the newest frame; returns how
    /// many were dropped.
    pub fn evict_unseen(&mut self, max_age_ns: u64) -> usize {
        let Some(latest) = self.latest_ns else { return 0 };
        let before = self.tracks.len();
        self.tracks.retain(|_, track| latest.saturating_sub(track.last_seen_ns()) <= max_age_ns);
        before - self.tracks.len()
    }

    /// The track of one agent.
    pub fn track(&self, id: u32) -> Option<&AgentTrack> {
        self.tracks.get(&id)
    }

    /// Every track, in no particular order.
    pub fn tracks(&self) -> impl Iterator<Item = (u32, &AgentTrack)> {
        self.tracks.iter().map(|(id, track)| (*id, track))
    }

    /// How many agents are tracked.
    pub fn len(&self) -> usize {
        self.tracks.len()
    }

    /// Whether no agent is tracked.
    pub fn is_empty(&self) -> bool {
        self.tracks.is_empty()
    }

    /// Timestamp of the newest observed frame, nanoseconds since the UNIX epoch.
    pub fn latest_ns(&self) -> Option<u64> {
        self.latest_ns
    }

    /// States kept per agent.
    pub fn history_len(&self) -> usize {
        self.history_len
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cogtraj_proto::AgentKind;

    fn car(id: u32, s: f32) -> AgentState {
        AgentState::new(id, AgentKind::Human).with_position(s, 0.0)
    }

    #[test]
    fn a_track_keeps_only_the_newest_states() {
        let mut scene = Scene::new(3);
        for k in 0..5u64 {
            scene.observe(k * 100, [&car(1, k as f32)]);
        }
        let track = scene.track(1).unwrap();
        let s: Vec<f32> = track.states().map(|t| t.state.s).collect();
        assert_eq!(s, [2.0, 3.0, 4.0]);
        assert_eq!(track.last_seen_ns(), 400);
    }

    #[test]
    fn agents_unseen_for_longer_than_the_limit_are_evicted() {
        let mut scene = Scene::new(4);
        scene.observe(0, [&car(1, 0.0), &car(2, 0.0)]);
        scene.observe(1_000, [&car(1, 1.0)]);
        assert_eq!(scene.evict_unseen(1_000), 0, "exactly at the limit stays");
        scene.observe(1_001, [&car(1, 2.0)]);
        assert_eq!(scene.evict_unseen(1_000), 1);
        assert!(scene.track(2).is_none());
        assert!(scene.track(1).is_some());
    }
}
