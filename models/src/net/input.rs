//! What the network reads: a window's features in a compact host form ([`Sample`]), the
//! standardisation of every input channel ([`InputScale`]), and batches of samples as tensors
//! ([`Batch`]).
//!
//! A sample keeps the target (agent 0) and its [`MAX_NEIGHBOURS`] nearest grid neighbours at the
//! current step; the empty grid cells are not stored. Per agent and history step it holds
//! [`STEP_VALUES`] numbers: present, the five QSA pair values, the 18 behaviour indices, `S` and
//! `P` (module docs of [`crate::features`]). The future is stored as offsets from the target's
//! current position (metres), so the network works in a target-centred road frame.

use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::window::WindowInput;
use crate::data::windows::{Dataset, Drop, FUTURE, HISTORY, State, Window};
use crate::features::behaviour::{BEHAVIOUR_FEATURES, tie_strength};
use crate::features::offline::OfflineFeatures;
use crate::features::online::OnlineFeatures;
use crate::features::priority::PRIORITY_FEATURES;
use crate::features::safety::PAIR_FEATURES;
use crate::features::{FeatureError, PairSlot, SLOTS, WindowFeatures};

/// Neighbours kept per window: the nearest at the current step.
pub const MAX_NEIGHBOURS: usize = 12;
/// Agents per window: the target and its neighbours.
pub const MAX_AGENTS: usize = 1 + MAX_NEIGHBOURS;
/// Numbers per agent and step: present, safety, behaviour, `S`, `P`.
pub const STEP_VALUES: usize = 1 + PAIR_FEATURES + BEHAVIOUR_FEATURES + 2 * PRIORITY_FEATURES;
/// Numbers per agent and step fed to the Priority-Aware encoder: `S` then `P` (or the absolute
/// state, ablation C).
pub const PRIORITY_INPUTS: usize = 2 * PRIORITY_FEATURES;
/// Road length that scales the absolute longitudinal position of ablation C, metres.
pub const ABSOLUTE_S_SCALE_M: f32 = 100.0;

pub(crate) const SAFETY_AT: usize = 1;
pub(crate) const BEHAVIOUR_AT: usize = SAFETY_AT + PAIR_FEATURES;
pub(crate) const DELTAS_AT: usize = BEHAVIOUR_AT + BEHAVIOUR_FEATURES;
pub(crate) const RELATIVE_AT: usize = DELTAS_AT + PRIORITY_FEATURES;

/// One window as the network reads it.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Sample {
    /// Agents stored: the target first, then neighbours by distance.
    pub agents: usize,
    /// The vehicle id of each stored agent (`[agents]`): lets a server share one agent's
    /// per-agent work between the windows of a frame.
    pub vehicles: Vec<u32>,
    /// `[agents, HISTORY, STEP_VALUES]`, flat.
    pub steps: Vec<f32>,
    /// The target's own states over the history (s, d, v_s, v_d, a_s, a_d; m, m/s, m/s^2).
    pub target_history: [[f32; PRIORITY_FEATURES]; HISTORY],
    /// True future minus the current position (metres); `None` past the recording's end.
    pub future: [Option<[f32; 2]>; FUTURE],
    /// The maneuver class, `lateral * 3 + longitudinal` (see [`Window::maneuver`]).
    pub maneuver: usize,
}

impl Sample {
    /// Compacts a window's features: the target and its nearest neighbours at the current step.
    pub fn new(
        features: &WindowFeatures,
        target_history: &[Option<State>; HISTORY],
        future: &[Option<State>; FUTURE],
        maneuver: usize,
    ) -> Sample {
        let now = HISTORY - 1;
        let distance = |slot: usize| {
            let at = (slot * HISTORY + now) * PRIORITY_FEATURES;
            features.relative[at].hypot(features.relative[at + 1])
        };
        let mut neighbours: Vec<usize> = (1..SLOTS).filter(|&k| features.vehicles[k].is_some()).collect();
        neighbours.sort_by(|&a, &b| distance(a).total_cmp(&distance(b)));
        neighbours.truncate(MAX_NEIGHBOURS);
        let slots: Vec<usize> = std::iter::once(0).chain(neighbours).collect();
        let vehicles = slots.iter().map(|&slot| features.vehicles[slot].unwrap_or(0)).collect();
        let mut steps = Vec::with_capacity(slots.len() * HISTORY * STEP_VALUES);
        for &slot in &slots {
            for k in 0..HISTORY {
                let at = slot * HISTORY + k;
                steps.push(features.present[at]);
                steps.extend_from_slice(&features.safety[at * PAIR_FEATURES..(at + 1) * PAIR_FEATURES]);
                steps.extend_from_slice(&features.behaviour[at * BEHAVIOUR_FEATURES..(at + 1) * BEHAVIOUR_FEATURES]);
                steps.extend_from_slice(&features.deltas[at * PRIORITY_FEATURES..(at + 1) * PRIORITY_FEATURES]);
                steps.extend_from_slice(&features.relative[at * PRIORITY_FEATURES..(at + 1) * PRIORITY_FEATURES]);
            }
        }
        let (target_history, future) = history_and_future(target_history, future);
        Sample { agents: slots.len(), vehicles, steps, target_history, future, maneuver }
    }

    /// The same sample from the window's occupied slots, in slot order (the target first), as
    /// `features` gave them ([`OnlineFeatures::slot_features`]), without assembling the 40-slot
    /// window: what a server's burn backend reads (the engine reads the slots in place,
    /// [`crate::net::window::SlotWindow`]).
    pub fn from_slots(
        slots: &[PairSlot],
        features: &OnlineFeatures,
        target_history: &[Option<State>; HISTORY],
        future: &[Option<State>; FUTURE],
        maneuver: usize,
    ) -> Sample {
        let mut sample = Sample::default();
        sample.fill_from_slots(slots, features, target_history, future, maneuver);
        sample
    }

    /// [`Sample::from_slots`] into `self`, reusing its buffers: a server's samples allocate
    /// nothing once each has held a full window. `slots` holds at most [`SLOTS`] entries, the
    /// target first.
    pub fn fill_from_slots(
        &mut self,
        slots: &[PairSlot],
        features: &OnlineFeatures,
        target_history: &[Option<State>; HISTORY],
        future: &[Option<State>; FUTURE],
        maneuver: usize,
    ) {
        let (chosen, agents) = nearest_slots(slots, features);
        self.agents = agents;
        self.vehicles.clear();
        self.vehicles.reserve(MAX_AGENTS);
        // Every value is written below: only a longer window than the last zeroes its growth.
        self.steps.reserve(MAX_AGENTS * HISTORY * STEP_VALUES);
        self.steps.truncate(self.agents * HISTORY * STEP_VALUES);
        self.steps.resize(self.agents * HISTORY * STEP_VALUES, 0.0);
        let target = slots.first().map(|slot| features.slot_steps(slot));
        for (&i, agent) in chosen[..agents].iter().zip(self.steps.chunks_exact_mut(HISTORY * STEP_VALUES)) {
            let (pair, own, steps) = (&slots[i].pair, features.own_features(&slots[i]), features.slot_steps(&slots[i]));
            self.vehicles.push(slots[i].vehicle);
            for (k, step) in agent.chunks_exact_mut(STEP_VALUES).enumerate() {
                step[0] = own.present[k];
                step[SAFETY_AT..BEHAVIOUR_AT].copy_from_slice(&pair.safety[k]);
                step[BEHAVIOUR_AT..DELTAS_AT].copy_from_slice(&own.behaviour[k]);
                step[DELTAS_AT..RELATIVE_AT].copy_from_slice(&own.deltas[k]);
                step[RELATIVE_AT..]
                    .copy_from_slice(&target.map_or([0.0; PRIORITY_FEATURES], |t| steps.relative_to(t, k)));
            }
        }
        (self.target_history, self.future) = history_and_future(target_history, future);
        self.maneuver = maneuver;
    }

    pub(crate) fn value(&self, agent: usize, step: usize, at: usize) -> f32 {
        self.steps[(agent * HISTORY + step) * STEP_VALUES + at]
    }

    /// The target's current position (s, d), metres.
    pub fn position(&self) -> [f32; 2] {
        [self.target_history[HISTORY - 1][0], self.target_history[HISTORY - 1][1]]
    }
}

/// The Priority-Aware inputs of one agent of `w` at one step, unscaled: `S` then `P`, or with
/// `absolute` the agent's own road state in place of `P` (ablation C; s scaled by
/// [`ABSOLUTE_S_SCALE_M`] / the position scale so it stays in range).
pub(crate) fn priority_inputs<W: WindowInput + ?Sized>(
    w: &W,
    agent: usize,
    k: usize,
    absolute: bool,
) -> [f32; PRIORITY_INPUTS] {
    let step = w.step(agent, k);
    let mut out = [0.0; PRIORITY_INPUTS];
    out[..PRIORITY_FEATURES].copy_from_slice(step.deltas);
    out[PRIORITY_FEATURES..].copy_from_slice(&step.relative);
    if absolute && step.present > 0.0 {
        for f in 0..PRIORITY_FEATURES {
            out[PRIORITY_FEATURES + f] += w.target_history()[k][f];
        }
        out[PRIORITY_FEATURES] /= ABSOLUTE_S_SCALE_M;
    }
    out
}

/// The slots a window holds, as indices into `slots` (a window's occupied slots in slot order,
/// the target first): the target, then its [`MAX_NEIGHBOURS`] nearest neighbours at the current
/// step by distance, ties in slot order; and how many there are.
pub(crate) fn nearest_slots(slots: &[PairSlot], features: &OnlineFeatures) -> ([usize; MAX_AGENTS], usize) {
    let now = HISTORY - 1;
    // A stable sort on the stack, each distance computed once.
    let others = slots.len().saturating_sub(1).min(SLOTS - 1);
    let mut distance = [0.0f32; SLOTS];
    if let Some(target) = slots.first().map(|slot| features.slot_steps(slot)) {
        for (d, slot) in distance.iter_mut().zip(slots) {
            let relative = features.slot_steps(slot).relative_to(target, now);
            *d = relative[0].hypot(relative[1]);
        }
    }
    let mut order = [0usize; SLOTS - 1];
    order.iter_mut().enumerate().for_each(|(k, o)| *o = k + 1);
    order[..others].sort_by(|&a, &b| distance[a].total_cmp(&distance[b]));
    let agents = 1 + others.min(MAX_NEIGHBOURS);
    let mut chosen = [0; MAX_AGENTS];
    chosen[1..agents].copy_from_slice(&order[..agents - 1]);
    (chosen, agents)
}

/// The target's own states over the history (zero where unknown) and its future as offsets
/// from its current position, as a [`Sample`] keeps them.
#[allow(clippy::type_complexity)]
fn history_and_future(
    target_history: &[Option<State>; HISTORY],
    future: &[Option<State>; FUTURE],
) -> ([[f32; PRIORITY_FEATURES]; HISTORY], [Option<[f32; 2]>; FUTURE]) {
    let history = history_values(target_history);
    let current = history[HISTORY - 1];
    (history, std::array::from_fn(|k| future[k].as_ref().map(|s| [s.s - current[0], s.d - current[1]])))
}

/// The target's own states over the history as a window keeps them: s, d, v_s, v_d, a_s, a_d
/// per step, zero where unknown.
pub(crate) fn history_values(target_history: &[Option<State>; HISTORY]) -> [[f32; PRIORITY_FEATURES]; HISTORY] {
    let fields = |s: &State| [s.s, s.d, s.v_s, s.v_d, s.a_s, s.a_d];
    std::array::from_fn(|k| target_history[k].as_ref().map_or([0.0; PRIORITY_FEATURES], fields))
}

/// The features of `windows` as samples, computed in parallel from the dataset's recordings,
/// with `drop` applied to the history (missing-data test sets). `progress` is told how many
/// windows are done, now and then.
///
/// # Errors
/// A [`FeatureError`] for a NaN or infinite state in the recordings.
pub fn samples(
    dataset: &Dataset,
    windows: &[&Window],
    drop: Option<Drop>,
    progress: impl Fn(usize) + Sync,
) -> Result<Vec<Sample>, FeatureError> {
    let features = OfflineFeatures::new(dataset);
    let done = std::sync::atomic::AtomicUsize::new(0);
    windows
        .par_iter()
        .map(|w| {
            let f = features.window(w, drop)?;
            let history = dataset.history(w, w.agent, drop);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
            if n.is_multiple_of(1024) {
                progress(n);
            }
            Ok(Sample::new(&f, &history, &dataset.future(w), w.maneuver()))
        })
        .collect()
}

/// Mean and standard deviation of every input channel over the present agent-steps of the
/// training samples; the batch builder standardises with them. Saved with the weights, so
/// training and serving scale alike.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputScale {
    /// QSA pair values (1/TTC, TET, TIT, SPR, DRV): mean, std.
    pub safety: [(f32, f32); PAIR_FEATURES],
    /// Behaviour indices: mean, std.
    pub behaviour: [(f32, f32); BEHAVIOUR_FEATURES],
    /// Priority inputs (`S`, then `P` or the absolute state): mean, std.
    pub priority: [(f32, f32); PRIORITY_INPUTS],
    /// Whether the priority inputs hold absolute states (ablation C).
    pub absolute: bool,
}

fn moments<const N: usize>(rows: impl Iterator<Item = [f32; N]>) -> [(f32, f32); N] {
    let (mut n, mut sum, mut sq) = (0f64, [0f64; N], [0f64; N]);
    for row in rows {
        n += 1.0;
        for k in 0..N {
            sum[k] += f64::from(row[k]);
            sq[k] += f64::from(row[k]).powi(2);
        }
    }
    std::array::from_fn(|k| {
        let mean = if n > 0.0 { sum[k] / n } else { 0.0 };
        let var = if n > 0.0 { sq[k] / n - mean * mean } else { 1.0 };
        (mean as f32, var.max(1e-8).sqrt().max(1e-3) as f32)
    })
}

impl InputScale {
    /// The moments of `samples` (the target's own zero pair values are left out of the safety
    /// channels).
    pub fn fit(samples: &[Sample], absolute: bool) -> InputScale {
        let steps = || {
            samples.iter().flat_map(|s| {
                (0..s.agents)
                    .flat_map(move |a| (0..HISTORY).map(move |k| (s, a, k)))
                    .filter(|(s, a, k)| s.value(*a, *k, 0) > 0.0)
            })
        };
        let safety = moments(
            steps().filter(|(_, a, _)| *a > 0).map(|(s, a, k)| std::array::from_fn(|f| s.value(a, k, SAFETY_AT + f))),
        );
        let behaviour = moments(steps().map(|(s, a, k)| std::array::from_fn(|f| s.value(a, k, BEHAVIOUR_AT + f))));
        let priority = moments(steps().map(|(s, a, k)| priority_inputs(s, a, k, absolute)));
        InputScale { safety, behaviour, priority, absolute }
    }
}

/// A batch of samples as tensors. `B` samples, `A` agents (the most of any sample; the rest
/// padded), `T` = 16 history steps.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Standardised QSA values per agent, time flattened: `[B, A, T * 5]` (zero for the target
    /// and for absent steps).
    pub safety: Tensor<3>,
    /// Standardised behaviour indices: `[B * A, T, 18]`.
    pub behaviour: Tensor<3>,
    /// Standardised priority inputs: `[B * A, T, 12]`.
    pub priority: Tensor<3>,
    /// Normalised adjacency with self loops at the current step, `D^-1/2 (W + I) D^-1/2` with
    /// the tie strengths `W` of the behaviour graph: `[B, A, A]`.
    pub adjacency: Tensor<3>,
    /// True where an agent slot is padding: `[B, A]`.
    pub padding: Tensor<2, Bool>,
    /// The target's current velocity, m/s: `[B, 2]`.
    pub velocity: Tensor<2>,
    /// True future offsets from the current position, metres: `[B, 25, 2]` (0 where unknown).
    pub future: Tensor<3>,
    /// 1 where the future step is known: `[B, 25]`.
    pub known: Tensor<2>,
    /// Lateral class (keep, left, right): `[B]`.
    pub lateral: Tensor<1, Int>,
    /// Longitudinal class (normal, brake, accelerate): `[B]`.
    pub longitudinal: Tensor<1, Int>,
}

/// [`InputScale`] made ready for packing: each standard deviation inverted once, so that
/// standardising a value is a subtraction and a multiplication.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Standardiser {
    safety: Moments<PAIR_FEATURES>,
    behaviour: Moments<BEHAVIOUR_FEATURES>,
    /// The priority inputs' two halves, `S` and `P` (or the absolute state).
    deltas: Moments<PRIORITY_FEATURES>,
    relative: Moments<PRIORITY_FEATURES>,
    absolute: bool,
}

/// The means and inverted standard deviations of `N` inputs, each in an array of its own, so
/// that standardising `N` values of known length is a few whole-vector operations (as slices
/// of pairs it was a loop of scalar steps per field, 6 % of an int8 pass at 64 targets).
#[derive(Debug, Clone, Copy)]
struct Moments<const N: usize> {
    mean: [f32; N],
    inverse: [f32; N],
}

impl<const N: usize> Moments<N> {
    /// The moments `(mean, std)` of `N` inputs, each standard deviation inverted.
    fn inverted(moments: &[(f32, f32)]) -> Self {
        Moments { mean: std::array::from_fn(|i| moments[i].0), inverse: std::array::from_fn(|i| 1.0 / moments[i].1) }
    }

    /// `out = (x - mean) * inverse`, element by element, into the first `N` values of `out`.
    #[inline(always)]
    fn standardise(&self, out: &mut [f32], x: &[f32; N]) {
        let out: &mut [f32; N] = (&mut out[..N]).try_into().expect("N values");
        for i in 0..N {
            out[i] = (x[i] - self.mean[i]) * self.inverse[i];
        }
    }
}

impl InputScale {
    /// The [`Standardiser`] of this scale.
    pub(crate) fn standardiser(&self) -> Standardiser {
        Standardiser {
            safety: Moments::inverted(&self.safety),
            behaviour: Moments::inverted(&self.behaviour),
            deltas: Moments::inverted(&self.priority[..PRIORITY_FEATURES]),
            relative: Moments::inverted(&self.priority[PRIORITY_FEATURES..]),
            absolute: self.absolute,
        }
    }
}

impl Standardiser {
    /// The network inputs of `agent` at step `k` of `s`, standardised: its pair values into
    /// `safety` (agents other than the target), its behaviour indices into `behaviour` and its
    /// priority inputs into `priority`. Nothing is written where the agent is absent.
    pub(crate) fn step<W: WindowInput + ?Sized>(
        &self,
        w: &W,
        agent: usize,
        k: usize,
        safety: &mut [f32],
        behaviour: &mut [f32],
        priority: &mut [f32],
    ) {
        let step = w.step(agent, k);
        if step.present == 0.0 {
            return;
        }
        if agent > 0 {
            self.safety.standardise(safety, step.safety);
        }
        self.behaviour.standardise(behaviour, step.behaviour);
        // `S` then `P` (or the absolute state), side by side.
        let (deltas, relative) = priority.split_at_mut(PRIORITY_FEATURES);
        if self.absolute {
            let inputs = priority_inputs(w, agent, k, true);
            let (s, p) = inputs.split_at(PRIORITY_FEATURES);
            self.deltas.standardise(deltas, s.try_into().expect("S"));
            self.relative.standardise(relative, p.try_into().expect("P"));
        } else {
            self.deltas.standardise(deltas, step.deltas);
            self.relative.standardise(relative, &step.relative);
        }
    }
}

impl Batch {
    /// Builds the tensors of `samples` on `device`.
    ///
    /// # Panics
    /// If `samples` is empty.
    pub fn new(samples: &[&Sample], scale: &InputScale, device: &Device) -> Batch {
        assert!(!samples.is_empty(), "a batch needs at least one sample");
        let (b, a, t) = (samples.len(), samples.iter().map(|s| s.agents).max().unwrap_or(1), HISTORY);
        let mut safety = vec![0f32; b * a * t * PAIR_FEATURES];
        let mut behaviour = vec![0f32; b * a * t * BEHAVIOUR_FEATURES];
        let mut priority = vec![0f32; b * a * t * PRIORITY_INPUTS];
        let mut adjacency = vec![0f32; b * a * a];
        let mut padding = vec![true; b * a];
        let (mut velocity, mut future, mut known) =
            (vec![0f32; b * 2], vec![0f32; b * FUTURE * 2], vec![0f32; b * FUTURE]);
        let mut classes = vec![0i64; b * 2];
        let standardiser = scale.standardiser();
        for (i, s) in samples.iter().enumerate() {
            for agent in 0..s.agents {
                let ia = i * a + agent;
                padding[ia] = false;
                for k in 0..t {
                    let at = ia * t + k;
                    standardiser.step(
                        s,
                        agent,
                        k,
                        &mut safety[at * PAIR_FEATURES..(at + 1) * PAIR_FEATURES],
                        &mut behaviour[at * BEHAVIOUR_FEATURES..(at + 1) * BEHAVIOUR_FEATURES],
                        &mut priority[at * PRIORITY_INPUTS..(at + 1) * PRIORITY_INPUTS],
                    );
                }
            }
            write_adjacency(s, &mut adjacency[i * a * a..(i + 1) * a * a], a);
            velocity[i * 2..i * 2 + 2].copy_from_slice(&s.velocity());
            for (k, f) in s.future.iter().enumerate() {
                if let Some(f) = f {
                    future[(i * FUTURE + k) * 2..(i * FUTURE + k) * 2 + 2].copy_from_slice(f);
                    known[i * FUTURE + k] = 1.0;
                }
            }
            classes[i * 2..i * 2 + 2].copy_from_slice(&[(s.maneuver / 3) as i64, (s.maneuver % 3) as i64]);
        }
        let f3 = |v: Vec<f32>, shape: [usize; 3]| Tensor::<3>::from_data(TensorData::new(v, shape), device);
        let priority = f3(priority, [b * a, t, PRIORITY_INPUTS]);
        let classes = Tensor::<2, Int>::from_data(TensorData::new(classes, [b, 2]), device);
        let class = |k: usize| classes.clone().narrow(1, k, 1).reshape([b]);
        Batch {
            safety: f3(safety, [b, a, t * PAIR_FEATURES]),
            behaviour: f3(behaviour, [b * a, t, BEHAVIOUR_FEATURES]),
            priority,
            adjacency: f3(adjacency, [b, a, a]),
            padding: Tensor::<2, Bool>::from_data(TensorData::new(padding, [b, a]), device),
            velocity: Tensor::<2>::from_data(TensorData::new(velocity, [b, 2]), device),
            future: f3(future, [b, FUTURE, 2]),
            known: Tensor::<2>::from_data(TensorData::new(known, [b, FUTURE]), device),
            lateral: class(0),
            longitudinal: class(1),
        }
    }

    /// The target's own priority inputs (agent 0 of `priority`): `[B, T, 12]`.
    pub fn target_priority(&self) -> Tensor<3> {
        let [b, a] = self.padding.dims();
        let [_, t, f] = self.priority.dims();
        self.priority.clone().reshape([b, a, t, f]).narrow(1, 0, 1).reshape([b, t, f])
    }

    /// The maneuver classes, `3 * lateral + longitudinal` (the decoder's mode index): `[B]`.
    pub fn maneuver(&self) -> Tensor<1, Int> {
        self.lateral.clone().mul_scalar(3) + self.longitudinal.clone()
    }

    /// Samples in the batch.
    pub fn len(&self) -> usize {
        self.velocity.dims()[0]
    }

    /// Whether the batch is empty (never: [`Batch::new`] refuses that).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The normalised adjacency `D^-1/2 (W + I) D^-1/2` of one sample at the current step into
/// `out` (`[a, a]`); padded agents get only their self loop.
pub(crate) fn write_adjacency<W: WindowInput + ?Sized>(w: &W, out: &mut [f32], a: usize) {
    let now = HISTORY - 1;
    // Each agent's position relative to the target, read once (a window's reads may compute it).
    let agents = w.agents().min(MAX_AGENTS);
    let mut position = [[0f32; 2]; MAX_AGENTS];
    for (agent, p) in position.iter_mut().enumerate().take(agents) {
        let relative = w.step(agent, now).relative;
        *p = [relative[0], relative[1]];
    }
    for i in 0..a {
        out[i * a + i] = 1.0;
        if i >= agents {
            continue;
        }
        for j in i + 1..agents {
            let (p, q) = (position[i], position[j]);
            let w = tie_strength((p[0] - q[0]).hypot(p[1] - q[1]));
            out[i * a + j] = w;
            out[j * a + i] = w;
        }
    }
    // A window holds at most MAX_AGENTS agents (padded batches too): no allocation per window.
    let mut degree = [0f32; MAX_AGENTS];
    for (i, d) in degree.iter_mut().enumerate().take(a) {
        *d = out[i * a..(i + 1) * a].iter().sum::<f32>().sqrt().recip();
    }
    for i in 0..a {
        for j in 0..a {
            out[i * a + j] *= degree[i] * degree[j];
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Two agents for 16 steps: the target at the origin, a neighbour 10 m ahead closing at
    /// 2 m/s; every future step 3 m along and 4 m across from the current position; maneuver
    /// 4 (left, brake).
    pub(crate) fn two_agents() -> Sample {
        let mut steps = vec![0f32; 2 * HISTORY * STEP_VALUES];
        for agent in 0..2 {
            for k in 0..HISTORY {
                let at = (agent * HISTORY + k) * STEP_VALUES;
                steps[at] = 1.0;
                steps[at + DELTAS_AT] = 4.0;
                if agent == 1 {
                    steps[at + SAFETY_AT] = 0.2;
                    steps[at + RELATIVE_AT] = 10.0;
                    steps[at + RELATIVE_AT + 2] = -2.0;
                }
                steps[at + BEHAVIOUR_AT] = 1.0 + agent as f32;
            }
        }
        let history = std::array::from_fn(|k| [100.0 + 4.0 * k as f32, 1.8, 20.0, 0.0, 0.0, 0.0]);
        let future = [Some([3.0, 4.0]); FUTURE];
        Sample { agents: 2, vehicles: vec![1, 2], steps, target_history: history, future, maneuver: 4 }
    }

    /// Every input is standardised as `(x - mean) * (1 / std)` with its own moments, bit for
    /// bit; the target gets no safety values and an absent step nothing at all.
    #[test]
    fn a_step_is_standardised_value_by_value() {
        let mut s = two_agents();
        let at = (HISTORY + 3) * STEP_VALUES;
        for (i, v) in s.steps[at + 1..at + STEP_VALUES].iter_mut().enumerate() {
            *v = (i as f32 * 0.37).sin() * 5.0;
        }
        s.steps[HISTORY * STEP_VALUES + 5 * STEP_VALUES] = 0.0;
        let scale = InputScale {
            safety: std::array::from_fn(|i| (0.1 * i as f32, 0.5 + i as f32)),
            behaviour: std::array::from_fn(|i| (-0.2 * i as f32, 0.3 + 0.1 * i as f32)),
            priority: std::array::from_fn(|i| (1.5 - 0.4 * i as f32, 2.0 + 0.7 * i as f32)),
            absolute: false,
        };
        let standardiser = scale.standardiser();
        let want = |x: f32, (mean, std): (f32, f32)| (x - mean) * (1.0 / std);
        let run = |agent: usize, k: usize| {
            let (mut safety, mut behaviour, mut priority) =
                ([9f32; PAIR_FEATURES], [9f32; BEHAVIOUR_FEATURES], [9f32; PRIORITY_INPUTS]);
            standardiser.step(&s, agent, k, &mut safety, &mut behaviour, &mut priority);
            (safety, behaviour, priority)
        };
        let (safety, behaviour, priority) = run(1, 3);
        let step = s.step(1, 3);
        let inputs = step.deltas.iter().chain(&step.relative);
        assert!(
            safety.iter().zip(step.safety).zip(scale.safety).all(|((g, &x), m)| g.to_bits() == want(x, m).to_bits())
        );
        assert!(
            behaviour
                .iter()
                .zip(step.behaviour)
                .zip(scale.behaviour)
                .all(|((g, &x), m)| g.to_bits() == want(x, m).to_bits())
        );
        assert!(
            priority.iter().zip(inputs).zip(scale.priority).all(|((g, &x), m)| g.to_bits() == want(x, m).to_bits())
        );
        let absolute = InputScale { absolute: true, ..scale.clone() }.standardiser();
        let mut got = [9f32; PRIORITY_INPUTS];
        absolute.step(&s, 1, 3, &mut [0.0; PAIR_FEATURES], &mut [0.0; BEHAVIOUR_FEATURES], &mut got);
        let inputs = priority_inputs(&s, 1, 3, true);
        assert!(got.iter().zip(inputs).zip(scale.priority).all(|((g, x), m)| g.to_bits() == want(x, m).to_bits()));
        assert_eq!(run(0, 3).0, [9.0; PAIR_FEATURES], "the target has no pair values");
        assert_eq!(run(1, 5), ([9.0; PAIR_FEATURES], [9.0; BEHAVIOUR_FEATURES], [9.0; PRIORITY_INPUTS]), "absent");
    }

    /// Two agents 10 m apart: tie 1 - 10/30 = 2/3, degrees 5/3 each, so the normalised
    /// adjacency is 0.6 on the diagonal and 0.4 off it; a padded third slot keeps its self loop.
    #[test]
    fn the_adjacency_is_normalised_with_self_loops() {
        let s = two_agents();
        let mut a = vec![0f32; 9];
        write_adjacency(&s, &mut a, 3);
        let expected = [0.6, 0.4, 0.0, 0.4, 0.6, 0.0, 0.0, 0.0, 1.0];
        for (got, want) in a.iter().zip(expected) {
            assert!((got - want).abs() < 1e-6, "{a:?}");
        }
    }

    /// Ablation C: the neighbour's absolute s is the target's s plus 10 m, over 100 m.
    #[test]
    fn absolute_inputs_add_the_target_state() {
        let s = two_agents();
        let p = priority_inputs(&s, 1, 15, true);
        assert!((p[PRIORITY_FEATURES] - (160.0 + 10.0) / ABSOLUTE_S_SCALE_M).abs() < 1e-6);
        assert!((p[PRIORITY_FEATURES + 2] - 18.0).abs() < 1e-6, "v_s 20 - 2");
        assert_eq!(priority_inputs(&s, 1, 15, false)[PRIORITY_FEATURES], 10.0);
    }

    #[test]
    fn a_batch_pads_to_its_largest_window_and_splits_the_maneuver() {
        let (big, mut small) = (two_agents(), two_agents());
        small.agents = 1;
        small.vehicles.truncate(1);
        small.steps.truncate(HISTORY * STEP_VALUES);
        let scale = InputScale::fit(std::slice::from_ref(&big), false);
        let b = Batch::new(&[&big, &small], &scale, &Device::default());
        assert_eq!(b.safety.dims(), [2, 2, HISTORY * PAIR_FEATURES]);
        assert_eq!(b.priority.dims(), [4, HISTORY, PRIORITY_INPUTS]);
        let padding: Vec<bool> = b.padding.into_data().try_to_vec().unwrap();
        assert_eq!(padding, [false, false, false, true]);
        let lat: Vec<i64> = b.lateral.into_data().convert::<i64>().try_to_vec().unwrap();
        let lon: Vec<i64> = b.longitudinal.into_data().convert::<i64>().try_to_vec().unwrap();
        assert_eq!((lat, lon), (vec![1, 1], vec![1, 1]));
    }
}
