//! [`WindowInput`]: one window's agents and steps as the network's inputs are packed from it,
//! whether it is held as a [`Sample`] or, on a server, read in place from the online feature
//! cache ([`SlotWindow`]): a server's windows are then never copied into samples (about 20 KB
//! per window of 9 agents).
//!
//! [`Windows`] is a frame's windows, indexable: a slice of samples, or [`SlotWindows`].

use std::borrow::Borrow;

use super::input::{
    BEHAVIOUR_AT, DELTAS_AT, MAX_AGENTS, RELATIVE_AT, SAFETY_AT, STEP_VALUES, Sample, history_values, nearest_slots,
};
use crate::data::windows::HISTORY;
use crate::features::behaviour::BEHAVIOUR_FEATURES;
use crate::features::online::OnlineFeatures;
use crate::features::priority::PRIORITY_FEATURES;
use crate::features::safety::PAIR_FEATURES;
use crate::features::{FeatureError, PairSlot, SLOTS};

/// The values of one agent at one history step (module docs of [`crate::features`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepInput<'a> {
    /// 1 where the agent is in the scene at the step, else 0.
    pub present: f32,
    /// Against the target: 1/TTC, TET, TIT, SPR, DRV (zero for the target itself).
    pub safety: &'a [f32; PAIR_FEATURES],
    /// BMI, BTI, BCI of the six centralities.
    pub behaviour: &'a [f32; BEHAVIOUR_FEATURES],
    /// `S`: the agent's own step deltas.
    pub deltas: &'a [f32; PRIORITY_FEATURES],
    /// `P`: the agent minus the target.
    pub relative: [f32; PRIORITY_FEATURES],
}

/// One window as the network's inputs are packed from it: the target (agent 0) and its nearest
/// neighbours, each with its 16 history steps.
pub trait WindowInput {
    /// Agents in the window, the target first.
    fn agents(&self) -> usize;
    /// The vehicle id of `agent`.
    fn vehicle(&self, agent: usize) -> u32;
    /// The values of `agent` at history step `k`.
    fn step(&self, agent: usize, k: usize) -> StepInput<'_>;
    /// The target's own states over the history (s, d, v_s, v_d, a_s, a_d; zero where unknown).
    fn target_history(&self) -> &[[f32; PRIORITY_FEATURES]; HISTORY];

    /// The target's current velocity (v_s, v_d), m/s.
    fn velocity(&self) -> [f32; 2] {
        current_velocity(self.target_history())
    }
}

/// The current velocity (v_s, v_d) of a target whose history is `history`, m/s.
fn current_velocity(history: &[[f32; PRIORITY_FEATURES]; HISTORY]) -> [f32; 2] {
    let now = history[HISTORY - 1];
    [now[2], now[3]]
}

impl WindowInput for Sample {
    fn agents(&self) -> usize {
        self.agents
    }

    fn vehicle(&self, agent: usize) -> u32 {
        self.vehicles.get(agent).copied().unwrap_or(0)
    }

    fn step(&self, agent: usize, k: usize) -> StepInput<'_> {
        let at = (agent * HISTORY + k) * STEP_VALUES;
        let values = &self.steps[at..at + STEP_VALUES];
        StepInput {
            present: values[0],
            safety: field(values, SAFETY_AT),
            behaviour: field(values, BEHAVIOUR_AT),
            deltas: field(values, DELTAS_AT),
            relative: *field(values, RELATIVE_AT),
        }
    }

    fn target_history(&self) -> &[[f32; PRIORITY_FEATURES]; HISTORY] {
        &self.target_history
    }
}

/// The `N` values of a step's field that starts at `from`.
fn field<const N: usize>(values: &[f32], from: usize) -> &[f32; N] {
    values[from..from + N].try_into().expect("a step holds every field")
}

impl<T: WindowInput + ?Sized> WindowInput for &T {
    fn agents(&self) -> usize {
        (**self).agents()
    }

    fn vehicle(&self, agent: usize) -> u32 {
        (**self).vehicle(agent)
    }

    fn step(&self, agent: usize, k: usize) -> StepInput<'_> {
        (**self).step(agent, k)
    }

    fn target_history(&self) -> &[[f32; PRIORITY_FEATURES]; HISTORY] {
        (**self).target_history()
    }
}

/// A frame's windows, one per target, as the engine packs them.
pub trait Windows: Sync {
    /// One window.
    type Window<'a>: WindowInput
    where
        Self: 'a;
    /// Windows in the frame.
    fn len(&self) -> usize;
    /// Window `i`.
    fn window(&self, i: usize) -> Self::Window<'_>;

    /// Whether the frame has no window.
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl<S: Borrow<Sample> + Sync> Windows for [S] {
    type Window<'a>
        = &'a Sample
    where
        S: 'a;

    fn len(&self) -> usize {
        <[S]>::len(self)
    }

    fn window(&self, i: usize) -> &Sample {
        self[i].borrow()
    }
}

impl<S: Borrow<Sample> + Sync> Windows for Vec<S> {
    type Window<'a>
        = &'a Sample
    where
        S: 'a;

    fn len(&self) -> usize {
        Vec::len(self)
    }

    fn window(&self, i: usize) -> &Sample {
        self[i].borrow()
    }
}

impl<S: Borrow<Sample> + Sync, const N: usize> Windows for [S; N] {
    type Window<'a>
        = &'a Sample
    where
        S: 'a;

    fn len(&self) -> usize {
        N
    }

    fn window(&self, i: usize) -> &Sample {
        self[i].borrow()
    }
}

/// A server's window of one target kept as its occupied slots ([`OnlineFeatures::slot_features`])
/// and the nearest of them the network reads, in the order a [`Sample`] would hold them: the
/// same inputs as [`Sample::fill_from_slots`] without copying them. Its buffers are kept from
/// frame to frame.
#[derive(Debug, Clone, Default)]
pub struct SlotWindow {
    slots: Vec<PairSlot>,
    /// The slots the window holds, the target first, then neighbours by distance.
    chosen: [usize; MAX_AGENTS],
    agents: usize,
    target_history: [[f32; PRIORITY_FEATURES]; HISTORY],
}

impl SlotWindow {
    /// The window of `target` at the last step of `features`, written over `self`.
    ///
    /// # Errors
    /// [`FeatureError::UnknownTarget`] when the target is not in the last scene.
    pub fn fill(&mut self, features: &OnlineFeatures, target: u32) -> Result<(), FeatureError> {
        // Room for a full grid, so that a window's buffer never grows while serving; the slots
        // it holds are written over in place.
        self.slots.reserve(SLOTS.saturating_sub(self.slots.len()));
        features.slot_features(target, &mut self.slots)?;
        (self.chosen, self.agents) = nearest_slots(&self.slots, features);
        self.target_history = history_values(&features.history(target));
        Ok(())
    }

    /// Every occupied slot of the window, the target first (what [`crate::features::scores`]
    /// reads).
    pub fn slots(&self) -> &[PairSlot] {
        &self.slots
    }

    /// The target's current velocity (v_s, v_d), m/s.
    pub fn velocity(&self) -> [f32; 2] {
        current_velocity(&self.target_history)
    }
}

/// A frame's [`SlotWindow`]s with the feature cache that holds their agents' own features.
#[derive(Debug, Clone, Copy)]
pub struct SlotWindows<'a> {
    /// The windows, one per target.
    pub windows: &'a [SlotWindow],
    /// The cache they were filled from, unchanged since.
    pub features: &'a OnlineFeatures,
}

/// One [`SlotWindow`] read with its feature cache.
#[derive(Debug, Clone, Copy)]
pub struct SlotWindowRef<'a> {
    window: &'a SlotWindow,
    features: &'a OnlineFeatures,
}

impl WindowInput for SlotWindowRef<'_> {
    fn agents(&self) -> usize {
        self.window.agents
    }

    fn vehicle(&self, agent: usize) -> u32 {
        self.window.slots[self.window.chosen[agent]].vehicle
    }

    fn step(&self, agent: usize, k: usize) -> StepInput<'_> {
        let slot = &self.window.slots[self.window.chosen[agent]];
        let own = self.features.own_features(slot);
        let target = self.features.slot_steps(&self.window.slots[0]);
        StepInput {
            present: own.present[k],
            safety: &slot.pair.safety[k],
            behaviour: &own.behaviour[k],
            deltas: &own.deltas[k],
            relative: self.features.slot_steps(slot).relative_to(target, k),
        }
    }

    fn target_history(&self) -> &[[f32; PRIORITY_FEATURES]; HISTORY] {
        &self.window.target_history
    }
}

impl Windows for SlotWindows<'_> {
    type Window<'b>
        = SlotWindowRef<'b>
    where
        Self: 'b;

    fn len(&self) -> usize {
        self.windows.len()
    }

    fn window(&self, i: usize) -> SlotWindowRef<'_> {
        SlotWindowRef { window: &self.windows[i], features: self.features }
    }
}
