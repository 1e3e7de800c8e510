//! The constant-acceleration baseline: every target keeps its current acceleration for 5 s (its
//! longitudinal speed stopping at 0), one mode with probability 1. See [`super::extrapolate`].

use cogtraj_proto::{ModelId, TargetPrediction};

use super::{UncertaintyGrowth, extrapolate, predict_each};
use crate::{PredictError, Predictor, Scene};

/// Predicts one mode by extrapolating each target's newest velocity and acceleration.
#[derive(Debug, Clone, Default)]
pub struct ConstantAcceleration {
    growth: UncertaintyGrowth,
}

impl ConstantAcceleration {
    /// The model id it reports.
    pub const MODEL_ID: &'static str = "constant-acceleration";

    /// A baseline with the given uncertainty growth.
    pub fn new(growth: UncertaintyGrowth) -> Self {
        Self { growth }
    }

    /// The prediction for one state: `out` reset for `id` and filled.
    pub fn predict_state(&self, id: u32, s: &cogtraj_proto::AgentState, out: &mut TargetPrediction) {
        out.reset(id, 1);
        out.probabilities[0] = 1.0;
        out.modes[0] = extrapolate([s.s, s.d], [s.v_s, s.v_d], [s.a_s, s.a_d], &self.growth);
    }
}

impl Predictor for ConstantAcceleration {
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
