//! The cognitive features of the paper, one definition used offline (training, evaluation) and
//! online (the server), so both see the same numbers.
//!
//! - [`safety`]: Quantitative Safety Assessment, target against each neighbour (eq. 3-13).
//! - [`behaviour`]: Driver Behavior Profiling on the dynamic geometric graph (eq. 14-22), with the
//!   graph algorithms in [`centrality`].
//! - [`priority`]: the Priority-Aware vectors S and P (section 4.2).
//!
//! Per-step values are computed once per step: an agent's centralities at a step depend only on
//! the scene at that step, and its state deltas only on its own states, so a past step never
//! changes. A window's features ([`WindowFeatures`]) are then assembled from the 18 steps ending
//! at its current step (16 of history and 2 before them for the differences) by [`assemble`].
//! [`offline`] computes the steps from a [`Dataset`](crate::data::windows::Dataset);
//! [`online`] keeps them per agent as frames arrive.
//!
//! Slots: 0 is the target, 1..=39 the cells of the 13 x 3 neighbour grid (`row * 13 + column`).
//! Shapes (row-major, flat `f32`): `present [40, 16]`, `safety [40, 16, 5]` (slot 0 zero),
//! `behaviour [40, 16, 18]`, `deltas [40, 16, 6]`, `relative [40, 16, 6]`.

pub mod behaviour;
pub mod centrality;
pub mod offline;
pub mod online;
pub mod pairs;
pub mod priority;
pub mod safety;
pub mod scores;
pub mod stream;

use crate::data::windows::{GRID_CELLS, HISTORY, State};
use behaviour::{BEHAVIOUR_FEATURES, Centralities, behaviour_window_into};
use pairs::PairSteps;
use priority::{PRIORITY_FEATURES, relative, step_delta};
use safety::{PAIR_FEATURES, pair_steps, with_exposure};

/// Agent slots of a window: the target and the 39 grid cells.
pub const SLOTS: usize = 1 + GRID_CELLS;
/// Steps kept per agent: the 16 of history and the 2 before them.
pub const STEPS_KEPT: usize = HISTORY + 2;

/// Why features cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FeatureError {
    /// A state holds NaN or an infinite value.
    #[error("agent {agent} has a NaN or infinite state")]
    NonFinite {
        /// The agent's id.
        agent: u32,
    },
    /// The target is not in the scene at the window's current step.
    #[error("target {target} is not in the scene at step {step}")]
    UnknownTarget {
        /// The target's id.
        target: u32,
        /// The step asked for.
        step: i64,
    },
    /// A frame's step is not after the previous one.
    #[error("step {got} is not after the previous step {previous}")]
    TimeBackwards {
        /// The last step observed.
        previous: i64,
        /// The step offered.
        got: i64,
    },
}

/// One agent's last [`STEPS_KEPT`] steps, oldest first, as the assembly reads them.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct AgentSteps {
    /// The vehicle's id.
    pub vehicle: u32,
    /// States; `None` where the agent was not in the scene.
    pub states: [Option<State>; STEPS_KEPT],
    /// Centralities at the same steps.
    pub centralities: [Option<Centralities>; STEPS_KEPT],
}

/// The features of one window, flat, shapes in the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowFeatures {
    /// The vehicle id in each slot (`None`: empty grid cell).
    pub vehicles: [Option<u32>; SLOTS],
    /// 1 where the slot's agent is in the scene at the step, else 0. `[40, 16]`.
    pub present: Vec<f32>,
    /// Target against the slot's agent: 1/TTC, TET, TIT, SPR, DRV. `[40, 16, 5]`.
    pub safety: Vec<f32>,
    /// BMI, BTI, BCI of the six centralities. `[40, 16, 18]`.
    pub behaviour: Vec<f32>,
    /// S: the agent's own step deltas. `[40, 16, 6]`.
    pub deltas: Vec<f32>,
    /// P: the agent minus the target. `[40, 16, 6]`.
    pub relative: Vec<f32>,
}

impl WindowFeatures {
    /// The largest absolute difference between two windows' features, over every tensor
    /// (infinite when the slots hold different vehicles).
    pub fn max_abs_diff(&self, other: &WindowFeatures) -> f32 {
        if self.vehicles != other.vehicles {
            return f32::INFINITY;
        }
        let pairs = [
            (&self.present, &other.present),
            (&self.safety, &other.safety),
            (&self.behaviour, &other.behaviour),
            (&self.deltas, &other.deltas),
            (&self.relative, &other.relative),
        ];
        pairs.iter().flat_map(|(a, b)| a.iter().zip(b.iter()).map(|(x, y)| (x - y).abs())).fold(0.0, f32::max)
    }
}

impl AgentSteps {
    /// `P` at history step `k` (0 to 15): this agent minus `target` (zero when either is
    /// unknown). A subtraction of two kept states, so computed where it is read rather than
    /// kept per window.
    pub fn relative_to(&self, target: &AgentSteps, k: usize) -> [f32; PRIORITY_FEATURES] {
        relative(self.states[k + 2].as_ref(), target.states[k + 2].as_ref())
    }
}

/// The safety features of one agent's window against the window's target over the 16 history
/// steps: what depends on the pair and is not a plain difference of states (`P` is one,
/// [`AgentSteps::relative_to`]), so what each window computes for each of its agents.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PairFeatures {
    /// Against the target: 1/TTC, TET, TIT, SPR, DRV (zero for the target itself).
    pub safety: [[f32; PAIR_FEATURES]; HISTORY],
}

impl PairFeatures {
    /// The pair features of `agent` in the window of `target` (`is_target`: the agent is the
    /// target, which has no safety values against itself).
    pub fn new(target: &AgentSteps, agent: &AgentSteps, is_target: bool) -> PairFeatures {
        let mut features = PairFeatures::default();
        features.set(target, agent, is_target);
        features
    }

    /// [`PairFeatures::new`] written over `self`, so a kept buffer of slots is filled in place.
    pub fn set(&mut self, target: &AgentSteps, agent: &AgentSteps, is_target: bool) {
        if is_target {
            self.safety = [[0.0; PAIR_FEATURES]; HISTORY];
        } else {
            let window = pair_steps(&target.states[2..], &agent.states[2..]);
            self.safety.iter_mut().zip(window).for_each(|(out, p)| *out = p);
        }
    }

    /// [`PairFeatures::set`] for a neighbour whose per-step safety values over the window are
    /// `steps` (kept by a [`pairs::PairMemory`]): the same numbers, past steps not recomputed.
    pub fn set_from_steps(&mut self, steps: &PairSteps) {
        self.safety.iter_mut().zip(with_exposure(steps.iter().copied())).for_each(|(out, p)| *out = p);
    }
}

/// One occupied slot of a window as a server builds it: the slot's vehicle, its pair features
/// against the target, and where its agent's own features are kept
/// ([`online::OnlineFeatures::own_features`]), read in place by every window that holds the
/// agent rather than copied into each.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PairSlot {
    /// The vehicle's id.
    pub vehicle: u32,
    /// The agent's index in the feature cache's last scene.
    pub agent: usize,
    /// Its features against the window's target.
    pub pair: PairFeatures,
}

/// The features of one agent's window that do not depend on the target: presence, behaviour
/// indices and step deltas over the 16 history steps. The same in every window that holds the
/// agent at the same step, so computed once per agent and step.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct OwnFeatures {
    /// 1 where the agent is in the scene at the step.
    pub present: [f32; HISTORY],
    /// BMI, BTI, BCI of the six centralities.
    pub behaviour: [[f32; BEHAVIOUR_FEATURES]; HISTORY],
    /// S: the agent's own step deltas.
    pub deltas: [[f32; PRIORITY_FEATURES]; HISTORY],
}

impl OwnFeatures {
    /// The target-free features of `agent`'s last 16 steps.
    pub fn new(agent: &AgentSteps) -> OwnFeatures {
        let mut own = OwnFeatures::default();
        own.set(agent);
        own
    }

    /// [`OwnFeatures::new`] written over `self`, so a kept buffer is filled in place.
    pub fn set(&mut self, agent: &AgentSteps) {
        let window = &agent.states[2..];
        behaviour_window_into(&agent.centralities, &mut self.behaviour);
        self.present = std::array::from_fn(|k| f32::from(u8::from(window[k].is_some())));
        self.deltas = std::array::from_fn(|k| step_delta(agent.states[k + 2].as_ref(), agent.states[k + 1].as_ref()));
    }
}

/// Assembles a window from the steps of its target (slot 0) and its grid neighbours.
pub fn assemble(slots: &[Option<AgentSteps>; SLOTS]) -> WindowFeatures {
    let h = HISTORY;
    let mut f = WindowFeatures {
        vehicles: std::array::from_fn(|k| slots[k].as_ref().map(|a| a.vehicle)),
        present: vec![0.0; SLOTS * h],
        safety: vec![0.0; SLOTS * h * PAIR_FEATURES],
        behaviour: vec![0.0; SLOTS * h * BEHAVIOUR_FEATURES],
        deltas: vec![0.0; SLOTS * h * PRIORITY_FEATURES],
        relative: vec![0.0; SLOTS * h * PRIORITY_FEATURES],
    };
    let Some(target) = &slots[0] else { return f };
    for (slot, agent) in slots.iter().enumerate() {
        let Some(agent) = agent else { continue };
        let (own, pair) = (OwnFeatures::new(agent), PairFeatures::new(target, agent, slot == 0));
        for k in 0..h {
            let at = slot * h + k;
            f.present[at] = own.present[k];
            f.behaviour[at * BEHAVIOUR_FEATURES..(at + 1) * BEHAVIOUR_FEATURES].copy_from_slice(&own.behaviour[k]);
            f.deltas[at * PRIORITY_FEATURES..(at + 1) * PRIORITY_FEATURES].copy_from_slice(&own.deltas[k]);
            f.relative[at * PRIORITY_FEATURES..(at + 1) * PRIORITY_FEATURES]
                .copy_from_slice(&agent.relative_to(target, k));
            f.safety[at * PAIR_FEATURES..(at + 1) * PAIR_FEATURES].copy_from_slice(&pair.safety[k]);
        }
    }
    f
}
