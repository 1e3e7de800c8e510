//! Physics baselines: predictors without learned parameters, the floor every model must beat.
//!
//! [`Extrapolation`] extrapolates each target's current state into one mode with probability 1
//! ([`extrapolate`]): with [`Motion::ConstantVelocity`], `mu(t) = p + v t`; with
//! [`Motion::ConstantAcceleration`], `mu(t) = p + v t + a t^2 / 2`, the longitudinal speed
//! stopping at 0; with [`Motion::LaneKeeping`], constant longitudinal speed while the lateral
//! position relaxes to the centre of the agent's lane, `d(t) = c + (d0 - c) exp(-t / tau)`
//! (`tau` = [`LANE_RELAXATION_S`]), the lane centre `c` estimated from the scene itself: the mean
//! lateral position of the agents in that lane now ([`lane_centre`]), so the baseline needs no
//! map. Uncertainty grows linearly with the horizon, with zero correlation; the growth rates are
//! round defaults, not fitted to data: treat the baselines' NLL accordingly.

use cogtraj_proto::{AgentState, FUTURE_STEPS, GaussianStep, ModelId, STEP_SECONDS, TargetPrediction};

use crate::{Frame, PredictError, Predictor};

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

/// Time constant of the lane-keeping baseline's return to the lane centre, seconds: a driver
/// who drifted off the centre is back within about three of them.
pub const LANE_RELAXATION_S: f32 = 1.5;

/// The centre of lane `lane`, metres across the road, estimated as the mean lateral position of
/// the `(lane, d)` pairs in that lane (the agents of one moment); `None` when none is.
pub fn lane_centre(lane: i32, agents: impl IntoIterator<Item = (i32, f32)>) -> Option<f32> {
    let (sum, n) = agents
        .into_iter()
        .filter(|(l, _)| *l == lane)
        .fold((0.0f64, 0u32), |(sum, n), (_, d)| (sum + f64::from(d), n + 1));
    (n > 0).then(|| (sum / f64::from(n)) as f32)
}

/// The lateral means of lane keeping: from `d0` towards `centre` with time constant
/// [`LANE_RELAXATION_S`], at each future step.
fn relax_to_centre(steps: &mut [GaussianStep; FUTURE_STEPS], d0: f32, centre: f32) {
    for (k, step) in steps.iter_mut().enumerate() {
        let t = (k + 1) as f32 * STEP_SECONDS;
        step.mu_d = centre + (d0 - centre) * (-t / LANE_RELAXATION_S).exp();
    }
}

/// Which motion a baseline keeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Motion {
    /// The current velocity, for 5 s.
    ConstantVelocity,
    /// The current velocity and acceleration, for 5 s.
    ConstantAcceleration,
    /// The current longitudinal speed, and the lateral position returning to the lane centre.
    LaneKeeping,
}

/// A physics baseline: one mode, probability 1, extrapolated from the newest state.
#[derive(Debug, Clone)]
pub struct Extrapolation {
    motion: Motion,
    growth: UncertaintyGrowth,
}

impl Extrapolation {
    /// A baseline keeping `motion`, its uncertainty growing by `growth`.
    pub fn new(motion: Motion, growth: UncertaintyGrowth) -> Self {
        Self { motion, growth }
    }

    /// The constant-velocity baseline with the default uncertainty growth.
    pub fn constant_velocity() -> Self {
        Self::new(Motion::ConstantVelocity, UncertaintyGrowth::default())
    }

    /// The constant-acceleration baseline with the default uncertainty growth.
    pub fn constant_acceleration() -> Self {
        Self::new(Motion::ConstantAcceleration, UncertaintyGrowth::default())
    }

    /// The lane-keeping baseline with the default uncertainty growth.
    pub fn lane_keeping() -> Self {
        Self::new(Motion::LaneKeeping, UncertaintyGrowth::default())
    }

    /// The name it reports as its model id: `constant-velocity`, `constant-acceleration` or
    /// `lane-keeping`.
    pub fn name(&self) -> &'static str {
        match self.motion {
            Motion::ConstantVelocity => "constant-velocity",
            Motion::ConstantAcceleration => "constant-acceleration",
            Motion::LaneKeeping => "lane-keeping",
        }
    }

    /// Whether [`Extrapolation::predict_state`] reads a lane centre.
    pub fn needs_lane_centre(&self) -> bool {
        self.motion == Motion::LaneKeeping
    }

    /// The prediction for one state: `out` reset for `id` and filled. `lane_centre` is the
    /// centre of the agent's lane (metres across, see [`lane_centre`]); lane keeping without it
    /// keeps the current lateral position.
    pub fn predict_state(&self, id: u32, s: &AgentState, lane_centre: Option<f32>, out: &mut TargetPrediction) {
        let (v, a) = match self.motion {
            Motion::ConstantVelocity => ([s.v_s, s.v_d], [0.0, 0.0]),
            Motion::ConstantAcceleration => ([s.v_s, s.v_d], [s.a_s, s.a_d]),
            Motion::LaneKeeping => ([s.v_s, 0.0], [0.0, 0.0]),
        };
        out.reset(id, 1);
        out.probabilities[0] = 1.0;
        out.modes[0] = extrapolate([s.s, s.d], v, a, &self.growth);
        if self.motion == Motion::LaneKeeping {
            relax_to_centre(&mut out.modes[0], s.d, lane_centre.unwrap_or(s.d));
        }
    }
}

impl Predictor for Extrapolation {
    fn model_id(&self) -> ModelId {
        ModelId::new(self.name())
    }

    fn predict(&mut self, frame: &Frame<'_>, out: &mut [TargetPrediction]) -> Result<(), PredictError> {
        let targets = frame.targets;
        if targets.len() != out.len() {
            return Err(PredictError::OutputLength { targets: targets.len(), out: out.len() });
        }
        for (&id, slot) in targets.iter().zip(out.iter_mut()) {
            let track = frame.scene.track(id).ok_or(PredictError::UnknownTarget { stream_id: frame.stream_id, id })?;
            let state = &track.latest().state;
            let centre = if self.needs_lane_centre() {
                lane_centre(state.lane, frame.scene.tracks().map(|(_, t)| (t.latest().state.lane, t.latest().state.d)))
            } else {
                None
            };
            self.predict_state(id, state, centre, slot);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scene;
    use cogtraj_proto::AgentKind;

    /// A car at s = 10 m, d = 1 m moving at (25, -0.5) m/s: at t = 5 s (the last step) it is at
    /// s = 10 + 125 = 135 m, d = 1 - 2.5 = -1.5 m, with sigma_s = 0.5 + 5 = 5.5 m.
    #[test]
    fn the_last_step_is_five_seconds_of_constant_velocity() {
        let mut scene = Scene::new(16);
        let car = AgentState::new(7, AgentKind::Human).with_position(10.0, 1.0).with_velocity(25.0, -0.5);
        scene.observe(0, [&car]);
        let mut out = [TargetPrediction::default()];
        Extrapolation::constant_velocity().predict(&Frame::new(0, &scene, &[7]), &mut out).unwrap();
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
        let err = Extrapolation::constant_velocity().predict(&Frame::new(3, &scene, &[1]), &mut out).unwrap_err();
        assert!(matches!(err, PredictError::UnknownTarget { stream_id: 3, id: 1 }));
    }

    #[test]
    fn a_mismatched_output_is_an_error() {
        let scene = Scene::new(16);
        let err = Extrapolation::constant_velocity().predict(&Frame::new(0, &scene, &[1, 2]), &mut []).unwrap_err();
        assert!(matches!(err, PredictError::OutputLength { targets: 2, out: 0 }));
    }

    /// A car 0.9 m left of its lane's centre drifting left at 0.5 m/s: lane keeping brings it
    /// back, `d(t) = c + 0.9 exp(-t / 1.5)`, and keeps its speed along the road.
    #[test]
    fn lane_keeping_returns_to_the_centre_of_the_lane() {
        let mut scene = Scene::new(16);
        let car = AgentState::new(1, AgentKind::Human).with_position(0.0, 4.56).with_velocity(20.0, 0.5).with_lane(1);
        let other =
            AgentState::new(2, AgentKind::Human).with_position(30.0, 3.46).with_velocity(20.0, 0.0).with_lane(1);
        let elsewhere = AgentState::new(3, AgentKind::Human).with_position(30.0, 0.0).with_lane(0);
        scene.observe(0, [&car, &other, &elsewhere]);
        let centre = lane_centre(1, [(1, 4.56), (1, 3.46), (0, 0.0)]).unwrap();
        assert!((centre - 4.01).abs() < 1e-5);
        assert_eq!(lane_centre(5, [(1, 4.56)]), None);
        let mut out = [TargetPrediction::default()];
        Extrapolation::lane_keeping().predict(&Frame::new(0, &scene, &[1]), &mut out).unwrap();
        let steps = out[0].modes[0];
        let expected = |t: f32| centre + (4.56 - centre) * (-t / LANE_RELAXATION_S).exp();
        assert!((steps[4].mu_d - expected(1.0)).abs() < 1e-4, "{} at 1 s", steps[4].mu_d);
        assert!((steps[24].mu_d - expected(5.0)).abs() < 1e-4);
        assert!((steps[24].mu_s - 100.0).abs() < 1e-3);
        assert_eq!(Extrapolation::lane_keeping().name(), "lane-keeping");
    }

    /// 20 m/s braking at 5 m/s^2 stops after 4 s and 40 m: at 5 s it still stands at 40 m.
    #[test]
    fn braking_stops_instead_of_reversing() {
        let steps = extrapolate([0.0, 0.0], [20.0, 0.0], [-5.0, 0.0], &UncertaintyGrowth::default());
        assert!((steps[4].mu_s - (20.0 - 2.5)).abs() < 1e-4, "1 s: 20 - 2.5");
        assert!((steps[19].mu_s - 40.0).abs() < 1e-3);
        assert!((steps[24].mu_s - 40.0).abs() < 1e-3);
    }
}
