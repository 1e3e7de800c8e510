//! Window features as frames arrive: the server's incremental path.
//!
//! [`OnlineFeatures`] takes one scene per 5 Hz step. For that step it builds the step's graph once
//! (all agents) and appends every agent's state and centralities to its ring of the last
//! [`STEPS_KEPT`] steps: work independent of the history length and, since every centrality is
//! local, proportional to the agents (see `perf/benches/features.rs`). It also computes,
//! once per agent, the features that do not depend on the target ([`OwnFeatures`]), which every
//! window holding the agent shares. A window is then assembled from the rings of the target and
//! its grid neighbours; the target's safety values against each neighbour at past steps are
//! kept in its ring ([`PairMemory`]), so a window computes them for its newest step only.
//!
//! Every buffer is kept from step to step (the step's [`StepGraph`], the rings of agents that
//! left, the scenes being sorted and filled, a target's pair memory once it held a full grid):
//! once a cache has seen its largest scene, or was made [`OnlineFeatures::with_capacity`] for
//! it, a step allocates nothing.
//!
//! Missed perception frames: when the step jumps by up to [`MAX_GAP_STEPS`] + 1, every agent seen
//! both before and after the gap is filled in by linear interpolation, and the filled steps get
//! their own graphs, exactly as the drop-k test sets are built offline. Longer gaps are not
//! filled: the steps stay unknown.

use std::collections::HashMap;
use std::sync::{Mutex, MutexGuard, PoisonError};

use super::behaviour::{Centralities, StepGraph};
use super::pairs::{PairMemory, PairSteps};
use super::safety::check_finite;
use super::{AgentSteps, FeatureError, OwnFeatures, PairSlot, SLOTS, STEPS_KEPT, WindowFeatures, assemble};
use crate::data::windows::{GRID_COLUMNS, GRID_REACH_M, HISTORY, State, neighbour_grid};

/// The longest run of missed steps filled by interpolation (1.6 s at 5 Hz).
pub const MAX_GAP_STEPS: i64 = 8;

/// One agent's last [`STEPS_KEPT`] steps, kept as the windows read them.
#[derive(Debug)]
struct Ring {
    /// The steps ending at `last`.
    steps: AgentSteps,
    /// The step of `steps`' last entry; [`NO_STEP`] for a ring with none.
    last: i64,
    /// The agent's safety values against its neighbours when it is a target, kept from step to
    /// step. Locked by whichever thread builds the agent's window (one at a time), so the
    /// windows of a frame are built from a shared cache.
    pairs: Mutex<PairMemory>,
}

/// Scenes of at least twice this many agents compute their own features on two threads. Chosen
/// past the measures' own threshold (48 nodes, `centrality::PARALLEL_NODES`), not tuned apart:
/// the gain was measured at 100 agents only (`docs/performance.md`, stop 33).
const OWN_PER_HALF: usize = 32;

/// The last step of a ring that holds none: far enough back that any step shifts it all out.
const NO_STEP: i64 = i64::MIN / 2;

impl Ring {
    fn new(vehicle: u32) -> Ring {
        Ring { steps: AgentSteps { vehicle, ..AgentSteps::default() }, last: NO_STEP, pairs: Mutex::default() }
    }

    /// Empties the ring for the agent `vehicle`.
    fn reset(&mut self, vehicle: u32) {
        self.steps = AgentSteps { vehicle, ..AgentSteps::default() };
        self.last = NO_STEP;
        self.pairs.get_mut().unwrap_or_else(PoisonError::into_inner).clear();
    }

    /// Appends `step` (after the ring's last one); the steps in between are unknown.
    fn push(&mut self, step: i64, state: State, centralities: Centralities) {
        let shift = step - self.last;
        shift_in_place(&mut self.steps, shift);
        self.steps.states[STEPS_KEPT - 1] = Some(state);
        self.steps.centralities[STEPS_KEPT - 1] = Some(centralities);
        self.last = step;
    }

    /// The state at the ring's last step.
    fn last_state(&self) -> Option<State> {
        self.steps.states[STEPS_KEPT - 1]
    }

    /// The agent's steps in the [`STEPS_KEPT`] steps ending at `step` (not before the ring's
    /// last), written over `out`.
    fn steps_into(&self, step: i64, out: &mut AgentSteps) {
        out.clone_from(&self.steps);
        shift_in_place(out, step - self.last);
    }
}

/// Moves `steps` `shift` steps on (older entries out at the front, unknown ones in at the end).
fn shift_in_place(steps: &mut AgentSteps, shift: i64) {
    match usize::try_from(shift) {
        Ok(0) => {}
        Ok(shift) if shift < STEPS_KEPT => {
            steps.states.rotate_left(shift);
            steps.centralities.rotate_left(shift);
            steps.states[STEPS_KEPT - shift..].fill(None);
            steps.centralities[STEPS_KEPT - shift..].fill(None);
        }
        _ => {
            steps.states = [None; STEPS_KEPT];
            steps.centralities = [None; STEPS_KEPT];
        }
    }
}

impl Clone for Ring {
    fn clone(&self) -> Ring {
        Ring { steps: self.steps.clone(), last: self.last, pairs: Mutex::new(lock(&self.pairs).clone()) }
    }
}

/// Locks `m`; a panic while it was held leaves a memory that is still right (each pair's values
/// are written before its last step is).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The per-stream feature cache.
#[derive(Debug, Clone, Default)]
pub struct OnlineFeatures {
    /// Every kept agent's ring, and where it is in `rings`; the rings of agents that left are
    /// `free` for the agents that come.
    rings: Vec<Ring>,
    index: HashMap<u32, usize>,
    free: Vec<usize>,
    last_step: Option<i64>,
    /// The last scene, sorted by id: where the grids of the windows are looked up.
    current: Vec<(u32, State)>,
    /// `current` along the road: each agent's lane, longitudinal position (m) and index in
    /// `current`, sorted by lane and position, so that a window's grid looks only at the agents
    /// near its target instead of the whole scene.
    by_road: Vec<(i32, f32, usize)>,
    /// For each agent of `current`, in the same order: its ring (whose steps end at the last
    /// step) and the features that do not depend on the target, shared by every window that
    /// holds it.
    own: Vec<(usize, OwnFeatures)>,
    /// Buffers kept from step to step, so that a step allocates nothing once the cache has seen
    /// its largest scene: the step's graph and centralities, the rings of the scene pushed
    /// last, the next scene, the scenes that fill a gap and the ids leaving.
    graph: StepGraph,
    centralities: Vec<Centralities>,
    pushed: Vec<usize>,
    scene: Vec<(u32, State)>,
    before: Vec<(u32, State)>,
    filled: Vec<(u32, State)>,
    leaving: Vec<u32>,
}

impl OnlineFeatures {
    /// An empty cache.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty cache with room for scenes of `agents` agents (and as many again that left
    /// within the kept steps), so that it does not grow while serving them.
    pub fn with_capacity(agents: usize) -> Self {
        let mut cache = Self::default();
        cache.rings.reserve(2 * agents);
        cache.index.reserve(2 * agents);
        cache.free.reserve(2 * agents);
        cache.pushed.reserve(agents);
        cache.leaving.reserve(2 * agents);
        for buffer in [&mut cache.current, &mut cache.scene, &mut cache.before, &mut cache.filled] {
            buffer.reserve(agents);
        }
        cache.by_road.reserve(agents);
        cache.own.reserve(agents);
        cache.centralities.reserve(agents);
        cache
    }

    /// The last step observed.
    pub fn last_step(&self) -> Option<i64> {
        self.last_step
    }

    /// Agents with kept steps.
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether no agent is kept.
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// Adds the scene of `step`: every agent's id and state. Filling a gap of up to
    /// [`MAX_GAP_STEPS`] steps first, as described in the module docs.
    ///
    /// # Errors
    /// [`FeatureError::TimeBackwards`] when `step` is not after the last one,
    /// [`FeatureError::NonFinite`] for a NaN or infinite state; the cache is unchanged then.
    pub fn observe(&mut self, step: i64, agents: &[(u32, State)]) -> Result<(), FeatureError> {
        if let Some(previous) = self.last_step.filter(|&p| step <= p) {
            return Err(FeatureError::TimeBackwards { previous, got: step });
        }
        for (id, s) in agents {
            check_finite(*id, s)?;
        }
        let mut now = std::mem::take(&mut self.scene);
        now.clear();
        now.extend_from_slice(agents);
        // Ids are unique in a scene: an unstable sort (which needs no buffer) orders them the same.
        now.sort_unstable_by_key(|(id, _)| *id);
        if let Some(last) = self.last_step.filter(|&l| step - l > 1 && step - l - 1 <= MAX_GAP_STEPS) {
            let mut before = std::mem::take(&mut self.before);
            before.clear();
            before.extend(now.iter().filter_map(|(id, _)| {
                let ring = self.ring(*id)?;
                ring.last_state().filter(|_| ring.last == last).map(|state| (*id, state))
            }));
            let mut filled = std::mem::take(&mut self.filled);
            for k in last + 1..step {
                let w = (k - last) as f32 / (step - last) as f32;
                filled.clear();
                filled.extend(before.iter().map(|(id, b)| {
                    let after = now.iter().find(|(j, _)| j == id).map(|(_, s)| s).unwrap_or(b);
                    (*id, b.lerp(after, w))
                }));
                self.push(k, &filled)?;
            }
            (self.before, self.filled) = (before, filled);
        }
        self.push(step, &now)?;
        // The old scene's buffer takes the next one.
        std::mem::swap(&mut self.current, &mut now);
        self.scene = now;
        self.by_road.clear();
        self.by_road.extend(self.current.iter().enumerate().map(|(k, (_, s))| (s.lane, s.s, k)));
        self.by_road.sort_unstable_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
        // Agents unseen for longer than the kept steps can no longer be in any window; their
        // rings are kept for the agents that come.
        self.leaving.clear();
        let gone = |&k: &usize| step - self.rings[k].last >= STEPS_KEPT as i64;
        self.leaving.extend(self.index.iter().filter(|(_, k)| gone(k)).map(|(id, _)| *id));
        for id in &self.leaving {
            if let Some(k) = self.index.remove(id) {
                self.free.push(k);
            }
        }
        // Every agent of the scene was just pushed: its ring's steps end at this step, and its
        // own features are written in place (1.6 KB each, which a push would move).
        self.own.resize_with(self.current.len(), Default::default);
        self.fill_own();
        Ok(())
    }

    /// Computes the last step's graph, centralities and own features again, into the buffers
    /// they came from: the same numbers (every step's computation is deterministic), so nothing
    /// a window or a later step reads changes. What it is for: a server idle between frames
    /// loses the step's code from the core's caches and branch predictors within a few
    /// milliseconds, and the next step then takes about half as long again; run in the last
    /// millisecond before that step, this brings it back to its back-to-back time
    /// (`docs/performance.md`, "Rehearsed before the frame"). Does nothing before the first step.
    pub fn rehearse(&mut self) {
        if self.current.is_empty() {
            return;
        }
        // The last scene's states were checked when it was observed.
        if self.graph.centralities_into(&self.current, &mut self.centralities).is_ok() {
            self.fill_own();
        }
    }

    /// Every agent's own features of the last step, from its ring (whose steps end there), in
    /// the order of `current`; on two threads for large scenes.
    fn fill_own(&mut self) {
        let rings = &self.rings;
        let fill = |pushed: &[usize], own: &mut [(usize, OwnFeatures)]| {
            for (&k, (ring, own)) in pushed.iter().zip(own) {
                *ring = k;
                own.set(&rings[k].steps);
            }
        };
        // Each agent's are its own: the two halves on two threads give the same numbers.
        let half = self.pushed.len() / 2;
        let (pushed_first, pushed_second) = self.pushed.split_at(half);
        let (own_first, own_second) = self.own.split_at_mut(half);
        crate::helper::join_shared(
            half >= OWN_PER_HALF,
            || fill(pushed_first, own_first),
            || fill(pushed_second, own_second),
        );
    }

    fn push(&mut self, step: i64, agents: &[(u32, State)]) -> Result<(), FeatureError> {
        self.graph.centralities_into(agents, &mut self.centralities)?;
        self.pushed.clear();
        for ((id, state), c) in agents.iter().zip(&self.centralities) {
            let (rings, free) = (&mut self.rings, &mut self.free);
            let k = *self.index.entry(*id).or_insert_with(|| match free.pop() {
                Some(k) => {
                    rings[k].reset(*id);
                    k
                }
                None => {
                    rings.push(Ring::new(*id));
                    rings.len() - 1
                }
            });
            self.rings[k].push(step, *state, *c);
            self.pushed.push(k);
        }
        self.last_step = Some(step);
        Ok(())
    }

    fn ring(&self, id: u32) -> Option<&Ring> {
        self.index.get(&id).map(|&k| &self.rings[k])
    }

    fn steps_of(&self, id: u32, step: i64) -> Option<AgentSteps> {
        let mut steps = AgentSteps::default();
        self.ring(id)?.steps_into(step, &mut steps);
        Some(steps)
    }

    /// The target's states over the 16 history steps ending at the last observed step (`None`
    /// where unknown): what [`crate::net::input::Sample::new`] needs beside the features.
    pub fn history(&self, target: u32) -> [Option<State>; HISTORY] {
        let history = |steps: &AgentSteps| std::array::from_fn(|k| steps.states[k + STEPS_KEPT - HISTORY]);
        // An agent of the last scene has its steps gathered already.
        let found = self.current.binary_search_by_key(&target, |(id, _)| *id).ok();
        if let Some(&(ring, _)) = found.and_then(|me| self.own.get(me)) {
            return history(&self.rings[ring].steps);
        }
        let steps = self.last_step.and_then(|step| self.steps_of(target, step));
        steps.as_ref().map_or([None; HISTORY], history)
    }

    /// The features of the window of `target` at the last observed step, its neighbours found
    /// with the same grid as the offline windows.
    ///
    /// # Errors
    /// [`FeatureError::UnknownTarget`] when the target is not in the last scene.
    pub fn window(&self, target: u32) -> Result<WindowFeatures, FeatureError> {
        Ok(assemble(&self.slots(target)?))
    }

    /// Every occupied slot of the window of `target`, in slot order (the target first): each
    /// agent's vehicle id, pair features and the index of its own features
    /// ([`OnlineFeatures::own_features`]), into `out` (resized; its slots' buffers are reused):
    /// the window without its 40-slot arrays, and without a copy of any agent's own features.
    ///
    /// # Errors
    /// [`FeatureError::UnknownTarget`] when the target is not in the last scene or has no steps.
    pub fn slot_features(&self, target: u32, out: &mut Vec<PairSlot>) -> Result<(), FeatureError> {
        let step = self.last_step.unwrap_or(0);
        let unknown = FeatureError::UnknownTarget { target, step };
        let found = self.current.binary_search_by_key(&target, |(id, _)| *id).ok();
        let Some(me) = found.filter(|&me| me < self.own.len()) else {
            out.clear();
            return Err(unknown);
        };
        let target_ring = &self.rings[self.own[me].0];
        let target_steps = &target_ring.steps;
        let mut memory = lock(&target_ring.pairs);
        let mut kept: PairSteps = Default::default();
        let grid = neighbour_grid(&self.current[me].1, self.near(me));
        let agents = std::iter::once(me).chain(grid.iter().flatten().flatten().copied());
        // The slots are written in place: a kept `out` holds its largest window already.
        out.resize_with(agents.clone().count(), Default::default);
        for (slot, agent) in out.iter_mut().zip(agents) {
            let steps = &self.rings[self.own[agent].0].steps;
            (slot.vehicle, slot.agent) = (steps.vehicle, agent);
            if agent == me {
                slot.pair.set(target_steps, steps, true);
            } else {
                memory.window(step, target_steps, steps, &mut kept);
                slot.pair.set_from_steps(&kept);
            }
        }
        Ok(())
    }

    /// The agents of the last scene (index in `current`, state) in the lanes beside and of agent
    /// `me`, within [`GRID_REACH_M`] along the road: every agent its grid can hold, and few more.
    fn near(&self, me: usize) -> impl Iterator<Item = (usize, &State)> + '_ {
        let centre = self.current[me].1;
        let at = |lane: i32, s: f32| self.by_road.partition_point(|&(l, p, _)| (l, p) < (lane, s));
        (centre.lane.saturating_sub(1)..=centre.lane.saturating_add(1))
            .flat_map(move |lane| {
                self.by_road[at(lane, centre.s - GRID_REACH_M)..at(lane, centre.s + GRID_REACH_M)].iter()
            })
            .filter(move |&&(_, _, k)| k != me)
            .map(|&(_, _, k)| (k, &self.current[k].1))
    }

    /// The features of `slot`'s agent that do not depend on the target, as kept for the last
    /// scene (`slot` from [`OnlineFeatures::slot_features`] since the last
    /// [`OnlineFeatures::observe`]).
    ///
    /// # Panics
    /// When `slot` names no agent of the last scene.
    pub fn own_features(&self, slot: &PairSlot) -> &OwnFeatures {
        &self.own[slot.agent].1
    }

    /// The steps of `slot`'s agent at the last scene (as [`OnlineFeatures::own_features`]): what
    /// its relative state against the window's target is computed from
    /// ([`AgentSteps::relative_to`]).
    ///
    /// # Panics
    /// When `slot` names no agent of the last scene.
    pub fn slot_steps(&self, slot: &PairSlot) -> &AgentSteps {
        &self.rings[self.own[slot.agent].0].steps
    }

    /// The steps of the window of `target` at the last observed step, slot by slot (slot 0 the
    /// target, then the 39 grid cells): what [`OnlineFeatures::window`] assembles.
    ///
    /// # Errors
    /// [`FeatureError::UnknownTarget`] when the target is not in the last scene.
    pub fn slots(&self, target: u32) -> Result<[Option<AgentSteps>; SLOTS], FeatureError> {
        let step = self.last_step.ok_or(FeatureError::UnknownTarget { target, step: 0 })?;
        let at = self.current.binary_search_by_key(&target, |(id, _)| *id);
        let me = at.map(|i| self.current[i].1).map_err(|_| FeatureError::UnknownTarget { target, step })?;
        let others = self.current.iter().filter(|(id, _)| *id != target).map(|(id, s)| (*id, s));
        let grid = neighbour_grid(&me, others);
        let mut slots: [Option<AgentSteps>; SLOTS] = std::array::from_fn(|_| None);
        slots[0] = self.steps_of(target, step);
        for (row, cells) in grid.iter().enumerate() {
            for (column, cell) in cells.iter().enumerate() {
                if let Some(id) = cell {
                    slots[1 + row * GRID_COLUMNS + column] = self.steps_of(*id, step);
                }
            }
        }
        Ok(slots)
    }
}
