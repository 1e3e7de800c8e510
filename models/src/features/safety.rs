//! Quantitative Safety Assessment (paper section 4.1, equations 3 to 13): time to collision,
//! time exposed and time integrated TTC, and the risk tendency index (SPR and DRV), for a
//! target `i` and a neighbour `j`.
//!
//! Per step, from positions `p`, velocities `v` and accelerations `a` (road-aligned, metres):
//! - `d = |p_i - p_j|`, `d_dot = (p_i - p_j) . (v_i - v_j) / d` (eq. 4); closing when
//!   `d_dot < 0`, then `TTC = -d / d_dot` (eq. 3). The network reads `1 / TTC`, 0 when not
//!   closing, clipped at [`INVERSE_TTC_MAX`] (coincident agents read the maximum), instead of an
//!   infinite TTC.
//! - SPR: `q = max(-(dv . dp) / |dv|^2, 0)`, the time to the closest approach; `R = exp(-q)` when
//!   `q > 0`, else 0. DRV: the same with accelerations, `R_dot = exp(-q_dot)` when `q_dot > 0`.
//!   No relative motion (`|dv| = 0`, or `|da| = 0` for DRV) means no risk: 0.
//!
//! Over the 16 steps of a history window (eq. 9 to 11), with `TTC* = 3 s` and each 5 Hz step
//! worth 0.2 s (the paper's `tau_sc` is 0.1 s at 10 Hz):
//! - `TET_k`: seconds among steps `0..=k` with `0 <= TTC <= TTC*`;
//! - `TIT_k`: the sum over those steps of `(TTC* - TTC) * 0.2 s`.

use glam::Vec2;

use super::FeatureError;
use crate::data::windows::{STEP_S, State};

/// The critical TTC threshold `TTC*`, seconds.
pub const TTC_CRITICAL_S: f32 = 3.0;
/// The largest inverse TTC fed to the network, 1/s (TTC of 0.1 s).
pub const INVERSE_TTC_MAX: f32 = 10.0;
/// Numbers per pair and step: inverse TTC, TET, TIT, SPR, DRV.
pub const PAIR_FEATURES: usize = 5;

fn position(s: &State) -> Vec2 {
    Vec2::new(s.s, s.d)
}
fn velocity(s: &State) -> Vec2 {
    Vec2::new(s.v_s, s.v_d)
}
fn acceleration(s: &State) -> Vec2 {
    Vec2::new(s.a_s, s.a_d)
}

/// `1 / TTC` of `i` against `j`, 1/s: 0 when not closing, [`INVERSE_TTC_MAX`] at most.
pub fn inverse_ttc(i: &State, j: &State) -> f32 {
    let dp = position(i) - position(j);
    let d = dp.length();
    if d <= 1e-6 {
        return INVERSE_TTC_MAX;
    }
    let d_dot = dp.dot(velocity(i) - velocity(j)) / d;
    if d_dot >= 0.0 { 0.0 } else { (-d_dot / d).min(INVERSE_TTC_MAX) }
}

/// `exp(-q)` for `q = max(-(dx . dp) / |dx|^2, 0)` with `dx` a relative velocity or
/// acceleration; 0 when `q` is 0 or there is no relative motion.
fn risk(dp: Vec2, dx: Vec2) -> f32 {
    let norm2 = dx.length_squared();
    if norm2 <= 1e-9 {
        return 0.0;
    }
    let q = -dx.dot(dp) / norm2;
    // Beyond `UNDERFLOW_Q` the exponential rounds to 0 anyway; saying so skips the library's
    // slow underflow path (which also sets errno), taken by every pair at a steady distance.
    if q > 0.0 && q < UNDERFLOW_Q { (-q).exp() } else { 0.0 }
}

/// `exp(-q)` is below half the least subnormal `f32` (`2^-150`, `e^-103.97`) from here on, so it
/// rounds to 0.
const UNDERFLOW_Q: f32 = 104.0;

/// The subjective risk perception indicator `R` (SPR) of a pair.
pub fn spr(i: &State, j: &State) -> f32 {
    risk(position(i) - position(j), velocity(i) - velocity(j))
}

/// The dynamic risk volatility indicator `R_dot` (DRV) of a pair.
pub fn drv(i: &State, j: &State) -> f32 {
    risk(position(i) - position(j), acceleration(i) - acceleration(j))
}

/// Checks that a state holds only finite numbers.
///
/// # Errors
/// [`FeatureError::NonFinite`] naming the agent.
pub fn check_finite(agent: u32, s: &State) -> Result<(), FeatureError> {
    let values = [s.s, s.d, s.v_s, s.v_d, s.a_s, s.a_d];
    if values.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(FeatureError::NonFinite { agent }) }
}

/// Numbers per pair and step that depend on that step's two states alone: inverse TTC, SPR,
/// DRV. TET and TIT are sums over them ([`with_exposure`]).
pub const STEP_PAIR_VALUES: usize = 3;

/// `[inverse TTC, SPR, DRV]` of `i` against `j` at one step; zero when either is absent.
pub fn pair_step(i: Option<&State>, j: Option<&State>) -> [f32; STEP_PAIR_VALUES] {
    match (i, j) {
        (Some(i), Some(j)) => [inverse_ttc(i, j), spr(i, j), drv(i, j)],
        _ => [0.0; STEP_PAIR_VALUES],
    }
}

/// The pair features `[inverse TTC, TET, TIT, SPR, DRV]` of a window's steps, oldest first,
/// from each step's [`pair_step`] values: TET and TIT run over the steps so far (eq. 9 to 11).
/// A step without both agents has an inverse TTC of 0, so it does not count towards them.
pub fn with_exposure(
    steps: impl Iterator<Item = [f32; STEP_PAIR_VALUES]>,
) -> impl Iterator<Item = [f32; PAIR_FEATURES]> {
    let mut tet = 0.0f32;
    let mut tit = 0.0f32;
    steps.map(move |[inv, spr, drv]| {
        // 0 <= TTC <= TTC*  <=>  1/TTC >= 1/TTC* (which is only reached when closing).
        if inv >= 1.0 / TTC_CRITICAL_S {
            tet += STEP_S as f32;
            tit += (TTC_CRITICAL_S - 1.0 / inv) * STEP_S as f32;
        }
        [inv, tet, tit, spr, drv]
    })
}

/// The pair features of a history window, `[step][inverse TTC, TET, TIT, SPR, DRV]`, from the
/// target's and the neighbour's states; steps where either is absent are zero and do not count
/// towards TET and TIT.
pub fn pair_window(target: &[Option<State>], neighbour: &[Option<State>]) -> Vec<[f32; PAIR_FEATURES]> {
    pair_steps(target, neighbour).collect()
}

/// [`pair_window`] step by step, without collecting.
pub fn pair_steps<'a>(
    target: &'a [Option<State>],
    neighbour: &'a [Option<State>],
) -> impl Iterator<Item = [f32; PAIR_FEATURES]> + 'a {
    with_exposure(target.iter().zip(neighbour).map(|(i, j)| pair_step(i.as_ref(), j.as_ref())))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn car(s: f32, v_s: f32, a_s: f32) -> State {
        State { s, v_s, a_s, ..State::default() }
    }

    /// Closing at 1 m/s from `q` metres, the closest approach is `q` seconds away: SPR is the
    /// library's `exp(-q)` bit for bit, a subnormal below the underflow cut-off and 0 past it.
    #[test]
    fn spr_far_in_time_is_the_exponential_down_to_zero() {
        for q in [50.0f32, 87.5, 100.0, 103.9, 103.99, 104.0, 110.0, 1e6] {
            let (i, j) = (car(0.0, 1.0, 0.0), car(q, 0.0, 0.0));
            assert_eq!(spr(&i, &j).to_bits(), (-q).exp().to_bits(), "q {q}");
        }
        assert!(spr(&car(0.0, 1.0, 0.0), &car(103.0, 0.0, 0.0)) > 0.0);
    }

    /// Target at s = 0 doing 20 m/s behind a car at s = 20 m doing 10 m/s: d = 20, d_dot = -10,
    /// TTC = 2 s, 1/TTC = 0.5. q = -(10 * -20) / 100 = 2, SPR = e^-2.
    #[test]
    fn two_vehicles_closing_at_a_known_speed() {
        let (i, j) = (car(0.0, 20.0, 0.0), car(20.0, 10.0, 0.0));
        assert!((inverse_ttc(&i, &j) - 0.5).abs() < 1e-6);
        assert!((spr(&i, &j) - (-2f32).exp()).abs() < 1e-6);
        assert_eq!(drv(&i, &j), 0.0, "no relative acceleration");
        // Seen from the leader the pair is closing just the same.
        assert!((inverse_ttc(&j, &i) - 0.5).abs() < 1e-6);
    }

    /// Closing at 10 m/s from 40 m, 2 m less per 0.2 s step: TTC 4.0, 3.8, ..., 1.0 s over 16
    /// steps. Steps with TTC <= 3 s are the last 11 (TTC 3.0 .. 1.0): TET = 11 * 0.2 = 2.2 s;
    /// TIT = 0.2 * sum(3 - TTC) = 0.2 * (0 + 0.2 + ... + 2.0) = 0.2 * 11 = 2.2 s^2.
    #[test]
    fn tet_and_tit_accumulate_over_the_window() {
        let target: Vec<Option<State>> = (0..16).map(|k| Some(car(2.0 * k as f32, 20.0, 0.0))).collect();
        // The lead's position is held at 40 m so the gap shrinks by 2 m a step while its
        // velocity says 10 m/s: TTC depends only on the instantaneous gap and closing speed.
        let lead: Vec<Option<State>> = vec![Some(car(40.0, 10.0, 0.0)); 16];
        let w = pair_window(&target, &lead);
        let last = w[15];
        assert!((last[1] - 2.2).abs() < 1e-4, "TET {}", last[1]);
        assert!((last[2] - 2.2).abs() < 1e-3, "TIT {}", last[2]);
        assert_eq!(w[4][1], 0.0, "TTC 3.2 s is not critical");
    }

    #[test]
    fn no_relative_motion_is_no_risk() {
        let (i, j) = (car(0.0, 25.0, 1.0), car(30.0, 25.0, 1.0));
        assert_eq!((inverse_ttc(&i, &j), spr(&i, &j), drv(&i, &j)), (0.0, 0.0, 0.0));
    }

    #[test]
    fn coincident_positions_read_the_maximum_without_nan() {
        let (i, j) = (car(5.0, 25.0, 0.0), car(5.0, 20.0, 0.0));
        assert_eq!(inverse_ttc(&i, &j), INVERSE_TTC_MAX);
        assert!(spr(&i, &j).is_finite() && drv(&i, &j).is_finite());
    }

    #[test]
    fn separating_vehicles_are_not_closing() {
        assert_eq!(inverse_ttc(&car(0.0, 10.0, 0.0), &car(20.0, 20.0, 0.0)), 0.0);
    }

    #[test]
    fn nan_input_is_an_error() {
        assert!(check_finite(3, &car(f32::NAN, 0.0, 0.0)).is_err());
        assert!(check_finite(3, &car(0.0, 1.0, 0.0)).is_ok());
    }
}
