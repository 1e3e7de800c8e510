//! The constant-velocity baseline: every target keeps its current velocity for 5 s.
//!
//! Mean: `mu(t) = p + v t` for `t = 0.2 s, 0.4 s, ... 5 s` ([`super::extrapolate`] without the
//! acceleration). Uncertainty grows linearly, `sigma_s(t) = sigma0_s + growth_s t` (likewise
//! across the road), with zero correlation. The growth rates are round defaults, not fitted to
//! data: treat the baseline's NLL accordingly.

use cogtraj_proto::{ModelId, TargetPrediction};

use super::{UncertaintyGrowth, extrapolate, predict_each};
use crate::{PredictError, Predictor, Scene};

/// Predicts one mode (probability 1) by extrapolating each target's newest velocity.
#[derive(Debug, Clone, Default)]
pub struct ConstantVelocity {
    growth: UncertaintyGrowth,
}

impl ConstantVelocity {
    /// The model id it reports.
    pub const MODEL_ID: &'static str = "constant-velocity";

    /// A baseline with the given uncertainty growth.
    pub fn new(growth: UncertaintyGrowth) -> Self {
        Self { growth }
    }

    /// The prediction for one state: `out` reset for `id` and filled.
    pub fn predict_state(&self, id: u32, s: &cogtraj_proto::AgentState, out: &mut TargetPrediction) {
        out.reset(id, 1);
        out.probabilities[0] = 1.0;
        out.modes[0] = extrapolate([s.s, s.d], [s.v_s, s.v_d], [0.0, 0.0], &self.growth);
    }
}

impl Predictor for ConstantVelocity {
    fn model_id(&self) -> ModelId {
        ModelId::new(Self::MODEL_ID)
    }

    fn predict(
        &mut self,
        stream_id: u32,
        scene: &Scene,
        targets: &[u32],
        out: &mut [TargetPrediction],
    ) -> Result<(), PredictError> {
        predict_each(stream_id, scene, targets, out, |id, state, slot| self.predict_state(id, state, slot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cogtraj_proto::{AgentKind, AgentState, FUTURE_STEPS};

    /// A car at s = 10 m, d = 1 m moving at (25, -0.5) m/s: at t = 5 s (the last step) it is at
    /// s = 10 + 125 = 135 m, d = 1 - 2.5 = -1.5 m, with sigma_s = 0.5 + 5 = 5.5 m.
    #[test]
    fn the_last_step_is_five_seconds_of_constant_velocity() {
        let mut scene = Scene::new(16);
        let car = AgentState::new(7, AgentKind::Human).with_position(10.0, 1.0).with_velocity(25.0, -0.5);
        scene.observe(0, [&car]);
        let mut out = [TargetPrediction::default()];
        ConstantVelocity::default().predict(0, &scene, &[7], &mut out).unwrap();
        let last = out[0].modes[0][FUTURE_STEPS - 1];
        assert!((last.mu_s - 135.0).abs() < 1e-4);
        assert!((last.mu_d + 1.5).abs() < 1e-5);
        assert!((last.sigma_s - 5.5).abs() < 1e-5);
        assert_eq!(out[0].mode_count, 1);
        assert_eq!(out[0].probabilities[0], 1.0);
        assert_eq!(out[0].agent_id, 7);
    }

    #[test]
    fn an_unknown_target_is_an_error() {
        let scene = Scene::new(16);
        let mut out = [TargetPrediction::default()];
        let err = ConstantVelocity::default().predict(3, &scene, &[1], &mut out).unwrap_err();
        assert!(matches!(err, PredictError::UnknownTarget { stream_id: 3, id: 1 }));
    }

    #[test]
    fn a_mismatched_output_is_an_error() {
        let scene = Scene::new(16);
        let err = ConstantVelocity::default().predict(0, &scene, &[1, 2], &mut []).unwrap_err();
        assert!(matches!(err, PredictError::OutputLength { targets: 2, out: 0 }));
    }
}
