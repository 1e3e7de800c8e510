//! Multiply-accumulates of the cognitive network, counted from its block formulas as the
//! inference engine ([`crate::engine`]) performs them; `models/tests/engine.rs` checks the count
//! against the engine's own tally of the work it did.
//!
//! What the engine does (`MODEL.md`, "Serving-aware structure"): windows packed by their real
//! agents (no padding); the DBP LSTM once per distinct agent of the frame; the input
//! projections of past steps cached across a stream's frames ([`crate::engine::cache`]), so in
//! steady state only each sequence's newest step is projected; the decoder's
//! constant input projected once per target (the context part) with the maneuver rows added per
//! mode; LSTMs skip the recurrent product at their first step (the state is zero). A server
//! runs the priority and DBP recurrences' first 15 steps ahead between frames
//! ([`crate::engine::Engine::prepare`], [`CognitiveConfig::prepare_macs`]): the sequences that
//! resume from there run one recurrent step in the frame ([`Projections`]), the same work in all. Per window
//! of `A` agents with `d` the token size: the QSA, DBP and priority tails (`10 d^2` per agent and
//! `2 d A` per agent for attention), the QSA graph product (`A^2 d`), the Leanformer (keys and
//! values per agent, one query), and the decoder (per mode, 24 recurrent steps and 25 MLP
//! steps). The direct count is a per-target implementation on padded windows: every agent's DBP
//! LSTM per window, every step's input projected, the decoder input projected at every step.

use super::CognitiveConfig;
use super::decoder::{LATERAL, LONGITUDINAL};
use super::input::PRIORITY_INPUTS;
use crate::data::windows::HISTORY;
use crate::features::behaviour::BEHAVIOUR_FEATURES;
use crate::features::safety::PAIR_FEATURES;
use cogtraj_proto::FUTURE_STEPS;

/// A uniform scene a budget is counted for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// Agents in the scene (each needs its shared per-agent work once).
    pub agents: usize,
    /// Targets predicted in the frame.
    pub targets: usize,
    /// Agents per target window, the target included.
    pub window_agents: usize,
}

/// Multiply-accumulates, split by where the work lives.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Budget {
    /// Per distinct agent: the DBP LSTM.
    pub shared: f64,
    /// Per window row (target-agent pair): the encoders, their tails, the fusion and the
    /// Leanformer.
    pub pairs: f64,
    /// Per target: the decoder and its heads.
    pub decoder: f64,
}

impl Budget {
    /// All of it.
    pub fn total(&self) -> f64 {
        self.shared + self.pairs + self.decoder
    }

    fn scaled(self, by: f64) -> Budget {
        Budget { shared: self.shared * by, pairs: self.pairs * by, decoder: self.decoder * by }
    }
}

/// What a frame takes from a stream's cache, per recurrent encoder: the sequence-steps whose
/// input projection it computes, and the sequences that resume from a state run ahead
/// (`engine::Engine::prepare`) and so run only their newest recurrent step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Projections {
    /// Priority LSTM: one sequence per window row.
    pub priority: usize,
    /// DBP LSTM: one sequence per distinct agent.
    pub behaviour: usize,
    /// Priority sequences resumed.
    pub priority_resumed: usize,
    /// DBP sequences resumed.
    pub behaviour_resumed: usize,
}

impl Projections {
    /// Without a cache: every step of every sequence.
    pub fn every_step(rows: usize, distinct_agents: usize) -> Projections {
        Projections {
            priority: rows * HISTORY,
            behaviour: distinct_agents * HISTORY,
            priority_resumed: 0,
            behaviour_resumed: 0,
        }
    }

    /// A cache in steady state (every sequence was in the stream's previous step): the newest
    /// step of each.
    pub fn newest_step(rows: usize, distinct_agents: usize) -> Projections {
        Projections { priority: rows, behaviour: distinct_agents, priority_resumed: 0, behaviour_resumed: 0 }
    }
}

/// One recurrent step of `h` units.
fn recurrent_step(h: usize) -> usize {
    h * 4 * h
}

/// `sequences` LSTMs over `steps` steps of `d_input` inputs and `h` units, with `projected`
/// sequence-steps projected and `resumed` sequences resuming at their last step: the input
/// projections plus the recurrence (none at the first step).
fn lstm(sequences: usize, projected: usize, resumed: usize, steps: usize, d_input: usize, h: usize) -> f64 {
    let recurrent = (sequences - resumed) * steps.saturating_sub(1) + resumed;
    (projected * d_input * 4 * h + recurrent * recurrent_step(h)) as f64
}

impl CognitiveConfig {
    /// Multiply-accumulates of one frame as the engine runs it: windows of `window_agents`
    /// agents each (the target included), `distinct_agents` distinct agents among them, with
    /// `projected` input projections computed.
    pub fn frame_macs(&self, window_agents: &[usize], distinct_agents: usize, projected: Projections) -> Budget {
        let (d, sw) = (self.d_model, &self.switches);
        let behaviour = sw.safety_module && sw.behaviour_profiling;
        let rows: usize = window_agents.iter().sum();
        let squares: usize = window_agents.iter().map(|a| a * a).sum();
        let (rows_f, squares_f) = (rows as f64, squares as f64);
        // Attention tail per row: Q, K, V, output (4 d^2), GLU (2 d^2), MLP (4 d^2); scores and
        // the weighted sum of values, 2 d per key.
        let tail = rows_f * (10 * d * d) as f64 + 2.0 * (d as f64) * squares_f;
        let mut shared = 0.0;
        let mut pairs = 0.0;
        if sw.safety_module {
            pairs += rows_f * ((HISTORY * PAIR_FEATURES * d) + d * d) as f64 + squares_f * d as f64 + tail;
        }
        if behaviour {
            let (projected, resumed) = (projected.behaviour, projected.behaviour_resumed);
            shared += lstm(distinct_agents, projected, resumed, HISTORY, BEHAVIOUR_FEATURES, self.d_behaviour);
            pairs += rows_f * ((self.d_behaviour + d) * d) as f64 + tail;
        }
        let hp = self.d_priority;
        let (projected, resumed) = (projected.priority, projected.priority_resumed);
        pairs += lstm(rows, projected, resumed, HISTORY, PRIORITY_INPUTS, hp) + rows_f * (hp * d) as f64 + tail;
        let streams = 1 + usize::from(sw.safety_module) + usize::from(behaviour);
        pairs += rows_f * (streams * d * d) as f64;
        let windows = window_agents.len() as f64;
        if sw.interaction {
            // Keys and values of every row; per window the query, the output, the FFN and the
            // attention over its agents.
            pairs += rows_f * (2 * d * d) as f64 + windows * (6 * d * d) as f64 + 2.0 * (d as f64) * rows_f;
        }
        let (m, h) = (if sw.multimodal { LATERAL * LONGITUDINAL } else { 1 }, self.d_decoder);
        let per_mode = (FUTURE_STEPS - 1) * recurrent_step(h) + FUTURE_STEPS * (h * h + h * 5);
        let heads = if sw.multimodal { d * (LATERAL + LONGITUDINAL) } else { 0 };
        let decoder = windows * (d * 4 * h + heads + m * per_mode) as f64;
        Budget { shared, pairs, decoder }
    }

    /// Multiply-accumulates of an `engine::Engine::prepare` for `rows` priority sequences and
    /// `distinct_agents` DBP sequences: each runs `HISTORY - 1` recurrent steps from a zero
    /// state (no product at the first).
    pub fn prepare_macs(&self, rows: usize, distinct_agents: usize) -> f64 {
        let behaviour = self.switches.safety_module && self.switches.behaviour_profiling;
        let steps = HISTORY - 2;
        let shared = if behaviour { distinct_agents * steps * recurrent_step(self.d_behaviour) } else { 0 };
        (shared + rows * steps * recurrent_step(self.d_priority)) as f64
    }

    /// Multiply-accumulates per target in a uniform `scene`: as the engine serves a stream in
    /// steady state (`serving`: past steps' projections cached), or for a direct per-target
    /// implementation on padded windows.
    pub fn budget(&self, scene: Scene, serving: bool) -> Budget {
        let targets = scene.targets.max(1);
        let windows = vec![scene.window_agents; targets];
        let rows = targets * scene.window_agents;
        if serving {
            let distinct = scene.agents.min(rows);
            let engine = self.frame_macs(&windows, distinct, Projections::newest_step(rows, distinct));
            return engine.scaled(1.0 / targets as f64);
        }
        // Direct: the DBP LSTM of every window agent, every step projected, and the decoder's
        // input projected at every step of every mode instead of once per target.
        let direct = self.frame_macs(&windows, rows, Projections::every_step(rows, rows)).scaled(1.0 / targets as f64);
        let (m, h, d) = (if self.switches.multimodal { 9 } else { 1 }, self.d_decoder, self.d_model);
        let projection = (m * FUTURE_STEPS * (d + LATERAL + LONGITUDINAL) * 4 * h) as f64;
        Budget { decoder: direct.decoder - (d * 4 * h) as f64 + projection, ..direct }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sharing can only remove work: the serving count never exceeds the direct one, and the
    /// decoder of nine modes costs nine times its one-mode form but for the heads and the
    /// context projection done once.
    #[test]
    fn sharing_removes_work_and_modes_multiply_the_decoder() {
        let scene = Scene { agents: 100, targets: 64, window_agents: 9 };
        let full = CognitiveConfig::new();
        let (serving, direct) = (full.budget(scene, true), full.budget(scene, false));
        assert!(serving.total() < direct.total());
        let single = CognitiveConfig::new().with_switches(super::super::Switches::ablation('E').unwrap());
        let one = single.budget(scene, true).decoder;
        let (d, h) = (32.0, 32.0);
        let once = d * 4.0 * h;
        assert!((serving.decoder - 6.0 * d - once - 9.0 * (one - once)).abs() < 1e-6);
    }
}
