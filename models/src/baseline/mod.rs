//! Physics baselines: predictors without learned parameters, the floor every model must beat.
//!
//! Both extrapolate the target's current state ([`extrapolate`]) into one mode with probability
//! 1; they differ only in whether the current acceleration is kept.

pub mod constant_acceleration;
pub mod constant_velocity;

use cogtraj_proto::{AgentState, FUTURE_STEPS, GaussianStep, STEP_SECONDS, TargetPrediction};

use crate::{PredictError, Scene};

/// How the uncertainty of an extrapolation grows with the horizon.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UncertaintyGrowth {
    /// Standard deviation along the road at t = 0, metres. Default 0.5.
    pub sigma0_s: f32,
    /// Growth of the standard deviation along the road, metres per second. Default 1.0.
    pub growth_s: f32,
    /// Standard deviation across the road at t = 0, metres. Default 0.2.
    pub sigma0_d: f32,
    /// Growth of the standard deviation across the road, metres per second. Default 0.3.
    pub growth_d: f32,
}

impl Default for UncertaintyGrowth {
    fn default() -> Self {
        Self { sigma0_s: 0.5, growth_s: 1.0, sigma0_d: 0.2, growth_d: 0.3 }
    }
}

/// The 25 future steps of a point at `(s, d)` moving with velocity `(v_s, v_d)` and
/// acceleration `(a_s, a_d)`: `mu(t) = p + v t + a t^2 / 2` at `t = 0.2 s .. 5 s`, except that the
/// longitudinal speed stops at 0 (vehicles on a highway do not reverse). `sigma` grows linearly
/// with `t`; the correlation is 0.
pub fn extrapolate(p: [f32; 2], v: [f32; 2], a: [f32; 2], growth: &UncertaintyGrowth) -> [GaussianStep; FUTURE_STEPS] {
    std::array::from_fn(|k| {
        let t = (k + 1) as f32 * STEP_SECONDS;
        // Longitudinal: decelerating to a stop at t_stop = -v / a, then standing.
        let t_s = if a[0] < 0.0 && v[0] > 0.0 { t.min(-v[0] / a[0]) } else { t };
        GaussianStep {
            mu_s: p[0] + v[0] * t_s + 0.5 * a[0] * t_s * t_s,
            mu_d: p[1] + v[1] * t + 0.5 * a[1] * t * t,
            sigma_s: growth.sigma0_s + growth.growth_s * t,
            sigma_d: growth.sigma0_d + growth.growth_d * t,
            rho: 0.0,
        }
    })
}

/// The batch loop both baselines share: `one` predicts each target from its newest state.
///
/// # Errors
/// [`PredictError::OutputLength`] or [`PredictError::UnknownTarget`], as [`crate::Predictor::predict`].
fn predict_each(
    stream_id: u32,
    scene: &Scene,
    targets: &[u32],
    out: &mut [TargetPrediction],
    one: impl Fn(u32, &AgentState, &mut TargetPrediction),
) -> Result<(), PredictError> {
    if targets.len() != out.len() {
        return Err(PredictError::OutputLength { targets: targets.len(), out: out.len() });
    }
    for (&id, slot) in targets.iter().zip(out.iter_mut()) {
        let track = scene.track(id).ok_or(PredictError::UnknownTarget { stream_id, id })?;
        one(id, &track.latest().state, slot);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 20 m/s braking at 5 m/s^2 stops after 4 s and 40 m: at 5 s it still stands at 40 m.
    #[test]
    fn braking_stops_instead_of_reversing() {
        let steps = extrapolate([0.0, 0.0], [20.0, 0.0], [-5.0, 0.0], &UncertaintyGrowth::default());
        assert!((steps[4].mu_s - (20.0 - 2.5)).abs() < 1e-4, "1 s: 20 - 2.5");
        assert!((steps[19].mu_s - 40.0).abs() < 1e-3);
        assert!((steps[24].mu_s - 40.0).abs() < 1e-3);
    }
}
