//! Multiply-accumulates of the cognitive network, counted from its block formulas, for a
//! serving-aware implementation (`MODEL.md`, "Serving-aware structure") and for a direct one.
//!
//! Serving-aware: work that depends on one agent alone (the DBP LSTM over the scene graph's
//! behaviour indices, the newest step's input projections) runs once per scene agent per frame
//! and is shared by every target; past steps' input projections are cached. Pair-specific work
//! (QSA, `P`, the attention tails, the Leanformer) and the decoder run per target. The direct
//! count runs everything per target and projects every step's input every frame.

use super::CognitiveConfig;
use super::input::PRIORITY_INPUTS;
use crate::data::windows::HISTORY;
use crate::features::behaviour::BEHAVIOUR_FEATURES;
use crate::features::safety::PAIR_FEATURES;
use cogtraj_proto::FUTURE_STEPS;

/// The scene a budget is counted for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Scene {
    /// Agents in the scene (each needs its shared per-agent work once).
    pub agents: usize,
    /// Targets predicted in the frame.
    pub targets: usize,
    /// Agents per target window, the target included.
    pub window_agents: usize,
}

/// Multiply-accumulates per target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Budget {
    /// Shared per-agent work, amortised over the frame's targets.
    pub shared: f64,
    /// Pair-specific work of the encoders and the Leanformer.
    pub pairs: f64,
    /// The decoder and its heads.
    pub decoder: f64,
}

impl Budget {
    /// All of it.
    pub fn total(&self) -> f64 {
        self.shared + self.pairs + self.decoder
    }
}

fn lstm_recurrence(steps: usize, h: usize) -> f64 {
    (steps.saturating_sub(1) * 4 * h * h) as f64
}

impl CognitiveConfig {
    /// Multiply-accumulates per target in `scene`; `serving` selects the serving-aware count.
    pub fn budget(&self, scene: Scene, serving: bool) -> Budget {
        let (d, a, t) = (self.d_model, scene.window_agents as f64, HISTORY);
        let sw = &self.switches;
        let behaviour = sw.safety_module && sw.behaviour_profiling;
        let tail = |d: usize| a * (10 * d * d) as f64 + 2.0 * a * a * d as f64;
        let projected_steps = if serving { 1 } else { t };
        // One agent's own DBP work: the newest step's projection and the recurrence.
        let dbp_agent = if behaviour {
            (projected_steps * BEHAVIOUR_FEATURES * 4 * self.d_behaviour) as f64 + lstm_recurrence(t, self.d_behaviour)
        } else {
            0.0
        };
        let shared = if serving { dbp_agent * scene.agents as f64 / scene.targets as f64 } else { dbp_agent * a };
        let mut pairs = 0.0;
        if sw.safety_module {
            pairs += a * ((HISTORY * PAIR_FEATURES * d) as f64 + a * d as f64 + (d * d) as f64) + tail(d);
        }
        if behaviour {
            pairs += a * ((self.d_behaviour + d) * d) as f64 + tail(d);
        }
        let hp = self.d_priority;
        pairs += a * ((projected_steps * PRIORITY_INPUTS * 4 * hp) as f64 + lstm_recurrence(t, hp) + (hp * d) as f64)
            + tail(d);
        let streams = 1 + usize::from(sw.safety_module) + usize::from(behaviour);
        pairs += a * (streams * d * d) as f64;
        if sw.interaction {
            pairs += a * (2 * d * d) as f64 + (2 * d * d) as f64 + 2.0 * a * d as f64 + (4 * d * d) as f64;
        }
        let (m, h) = (if sw.multimodal { 9 } else { 1 }, self.d_decoder);
        let decoder_input = if serving { 1 } else { FUTURE_STEPS };
        let decoder = (m * decoder_input * (d + 6) * 4 * h) as f64
            + m as f64 * lstm_recurrence(FUTURE_STEPS, h)
            + (m * FUTURE_STEPS * (h * h + 5 * h)) as f64
            + if sw.multimodal { (6 * d) as f64 } else { 0.0 };
        Budget { shared, pairs, decoder }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Sharing can only remove work: the serving count never exceeds the direct one, and the
    /// decoder of nine modes costs nine times its one-mode form less the heads.
    #[test]
    fn sharing_removes_work_and_modes_multiply_the_decoder() {
        let scene = Scene { agents: 100, targets: 64, window_agents: 13 };
        let full = CognitiveConfig::new();
        let (serving, direct) = (full.budget(scene, true), full.budget(scene, false));
        assert!(serving.total() < direct.total());
        let single = CognitiveConfig::new().with_switches(super::super::Switches::ablation('E').unwrap());
        let one = single.budget(scene, true).decoder;
        assert!((serving.decoder - 6.0 * 32.0 - 9.0 * one).abs() < 1e-6);
    }
}
