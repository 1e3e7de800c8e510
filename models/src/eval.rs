//! The evaluation protocol of `MODEL.md` ("Evaluation protocol"), one implementation for every
//! predictor.
//!
//! Per test window, from the predicted modes and the window's true future (metres, road-aligned):
//! - RMSE at 1..5 s (future steps 5, 10, 15, 20, 25) of the **most likely mode by the model's own
//!   probabilities**, over the windows whose future reaches that horizon:
//!   `sqrt(mean of squared Euclidean error)`. The true maneuver is never used to pick a mode.
//! - minADE / minFDE: the smallest, over modes, mean Euclidean error over the 25 steps and error
//!   at the last step, averaged over the windows whose future is complete.
//! - NLL at 1..5 s: `-ln sum_m p_m N(y; mu_m, Sigma_m)` of the bivariate Gaussian mixture,
//!   averaged over the windows reaching the horizon (nats).
//!
//! [`bootstrap`] puts a 95 % interval on each metric by resampling vehicles (not windows: the
//! windows of one vehicle are not independent), so a difference of a few percent can be told
//! from noise.

use cogtraj_proto::{FUTURE_STEPS, GaussianStep, TargetPrediction};

use crate::data::State;

/// Future step indices of the horizons 1, 2, 3, 4 and 5 s.
pub const HORIZON_STEPS: [usize; 5] = [4, 9, 14, 19, 24];

/// Sums over test windows; [`Accumulator::report`] turns them into the metrics.
#[derive(Debug, Clone, Default)]
pub struct Accumulator {
    squared_error: [f64; 5],
    nll: [f64; 5],
    at_horizon: [u64; 5],
    min_ade: f64,
    min_fde: f64,
    complete: u64,
    windows: u64,
}

/// The metrics of one predictor on one test set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Report {
    /// Windows evaluated.
    pub windows: u64,
    /// RMSE of the most likely mode at 1..5 s, metres.
    pub rmse: [f64; 5],
    /// Mean minimum-over-modes average displacement error, metres (complete futures).
    pub min_ade: f64,
    /// Mean minimum-over-modes final displacement error, metres (complete futures).
    pub min_fde: f64,
    /// Mixture negative log-likelihood at 1..5 s, nats.
    pub nll: [f64; 5],
}

fn error(step: &GaussianStep, truth: &State) -> f64 {
    f64::from((step.mu_s - truth.s).hypot(step.mu_d - truth.d))
}

/// The density of the bivariate Gaussian of `step` at `truth` (1/m^2).
fn density(step: &GaussianStep, truth: &State) -> f64 {
    let (sx, sy) = (f64::from(step.sigma_s).max(1e-3), f64::from(step.sigma_d).max(1e-3));
    let rho = f64::from(step.rho).clamp(-0.999, 0.999);
    let (dx, dy) = (f64::from(truth.s - step.mu_s) / sx, f64::from(truth.d - step.mu_d) / sy);
    let q = (dx * dx - 2.0 * rho * dx * dy + dy * dy) / (1.0 - rho * rho);
    (-q / 2.0).exp() / (2.0 * std::f64::consts::PI * sx * sy * (1.0 - rho * rho).sqrt())
}

/// One window's contribution to every metric.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WindowScore {
    /// Squared error of the most likely mode at 1..5 s, m², where the future reaches.
    pub squared_error: [Option<f64>; 5],
    /// Mixture NLL at 1..5 s, nats, where the future reaches.
    pub nll: [Option<f64>; 5],
    /// minADE and minFDE, metres, when the future is complete.
    pub min_ade_fde: Option<(f64, f64)>,
}

impl WindowScore {
    /// The score of `prediction` against the true future (`None` past the recording's end);
    /// `None` when the prediction has no mode.
    pub fn of(prediction: &TargetPrediction, future: &[Option<State>; FUTURE_STEPS]) -> Option<WindowScore> {
        let modes: Vec<(f32, &[GaussianStep; FUTURE_STEPS])> = prediction.modes().collect();
        let best = prediction.most_likely()?;
        let mut score = WindowScore::default();
        for (h, &k) in HORIZON_STEPS.iter().enumerate() {
            let Some(truth) = &future[k] else { continue };
            score.squared_error[h] = Some(error(&best[k], truth).powi(2));
            let likelihood: f64 = modes.iter().map(|(p, steps)| f64::from(*p) * density(&steps[k], truth)).sum();
            score.nll[h] = Some(-likelihood.max(1e-300).ln());
        }
        if future.iter().all(Option::is_some) {
            let truth: Vec<&State> = future.iter().flatten().collect();
            let ade = |steps: &[GaussianStep; FUTURE_STEPS]| {
                steps.iter().zip(&truth).map(|(s, t)| error(s, t)).sum::<f64>() / FUTURE_STEPS as f64
            };
            let fde = |steps: &[GaussianStep; FUTURE_STEPS]| error(&steps[FUTURE_STEPS - 1], truth[FUTURE_STEPS - 1]);
            score.min_ade_fde = Some((
                modes.iter().map(|(_, s)| ade(s)).fold(f64::INFINITY, f64::min),
                modes.iter().map(|(_, s)| fde(s)).fold(f64::INFINITY, f64::min),
            ));
        }
        Some(score)
    }
}

impl Accumulator {
    /// Adds one window: its prediction and its true future (`None` past the recording's end).
    pub fn add(&mut self, prediction: &TargetPrediction, future: &[Option<State>; FUTURE_STEPS]) {
        if let Some(score) = WindowScore::of(prediction, future) {
            self.push(&score);
        }
    }

    /// Adds one window's score.
    pub fn push(&mut self, score: &WindowScore) {
        self.windows += 1;
        for h in 0..5 {
            if let (Some(e), Some(nll)) = (score.squared_error[h], score.nll[h]) {
                self.squared_error[h] += e;
                self.nll[h] += nll;
                self.at_horizon[h] += 1;
            }
        }
        if let Some((ade, fde)) = score.min_ade_fde {
            self.min_ade += ade;
            self.min_fde += fde;
            self.complete += 1;
        }
    }

    /// Adds everything `other` holds.
    pub fn merge(&mut self, other: &Accumulator) {
        for h in 0..5 {
            self.squared_error[h] += other.squared_error[h];
            self.nll[h] += other.nll[h];
            self.at_horizon[h] += other.at_horizon[h];
        }
        self.min_ade += other.min_ade;
        self.min_fde += other.min_fde;
        self.complete += other.complete;
        self.windows += other.windows;
    }

    /// The metrics so far (NaN where no window reached a horizon).
    pub fn report(&self) -> Report {
        let per = |sum: f64, n: u64| if n == 0 { f64::NAN } else { sum / n as f64 };
        Report {
            windows: self.windows,
            rmse: std::array::from_fn(|h| per(self.squared_error[h], self.at_horizon[h]).sqrt()),
            min_ade: per(self.min_ade, self.complete),
            min_fde: per(self.min_fde, self.complete),
            nll: std::array::from_fn(|h| per(self.nll[h], self.at_horizon[h])),
        }
    }
}

/// A metric's 95 % interval: the 2.5 and 97.5 percentiles over bootstrap resamples.
pub type Interval = (f64, f64);

/// [`Report`]'s metrics as 95 % intervals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intervals {
    /// RMSE at 1..5 s, metres.
    pub rmse: [Interval; 5],
    /// minADE, metres.
    pub min_ade: Interval,
    /// minFDE, metres.
    pub min_fde: Interval,
    /// NLL at 1..5 s, nats.
    pub nll: [Interval; 5],
}

/// Percentile bootstrap over groups (one group per vehicle, holding that vehicle's windows):
/// `resamples` times, as many groups as there are are drawn with replacement and the metrics
/// computed on their windows. The draws depend only on `seed` and the number of groups, so two
/// models' groups in the same order are resampled alike (paired).
pub fn bootstrap_reports(groups: &[Accumulator], resamples: usize, seed: u64) -> Vec<Report> {
    let mut rng = crate::random::SplitMix64::new(seed);
    (0..resamples.max(1))
        .map(|_| {
            let mut acc = Accumulator::default();
            for _ in 0..groups.len() {
                acc.merge(&groups[rng.index(groups.len())]);
            }
            acc.report()
        })
        .collect()
}

/// Each metric's 2.5 and 97.5 percentiles over resampled reports (NaN resamples, where no drawn
/// window reaches a horizon, left out).
pub fn intervals(reports: &[Report]) -> Intervals {
    let interval = |metric: &dyn Fn(&Report) -> f64| central_95(reports.iter().map(metric));
    Intervals {
        rmse: std::array::from_fn(|h| interval(&|r| r.rmse[h])),
        min_ade: interval(&|r| r.min_ade),
        min_fde: interval(&|r| r.min_fde),
        nll: std::array::from_fn(|h| interval(&|r| r.nll[h])),
    }
}

/// The 2.5 and 97.5 percentiles of the finite `values`; NaN when there are none.
pub fn central_95(values: impl Iterator<Item = f64>) -> Interval {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.025), at(0.975))
}

/// The 95 % intervals of [`bootstrap_reports`].
pub fn bootstrap(groups: &[Accumulator], resamples: usize, seed: u64) -> Intervals {
    intervals(&bootstrap_reports(groups, resamples, seed))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn prediction(modes: &[(f32, f32)]) -> TargetPrediction {
        let mut p = TargetPrediction::default();
        p.reset(1, modes.len() as u32);
        for (m, &(prob, offset)) in modes.iter().enumerate() {
            p.probabilities[m] = prob;
            for (k, step) in p.modes[m].iter_mut().enumerate() {
                *step = GaussianStep { mu_s: k as f32 + offset, mu_d: 0.0, sigma_s: 1.0, sigma_d: 1.0, rho: 0.0 };
            }
        }
        p
    }

    fn truth() -> [Option<State>; FUTURE_STEPS] {
        std::array::from_fn(|k| Some(State { s: k as f32, ..State::default() }))
    }

    /// Two modes: the likely one 3 m off along the road, the unlikely one exact. RMSE follows the
    /// likely mode (3 m at every horizon); minADE and minFDE follow the exact one (0).
    #[test]
    fn rmse_follows_the_most_likely_mode_and_min_errors_the_best() {
        let mut acc = Accumulator::default();
        acc.add(&prediction(&[(0.8, 3.0), (0.2, 0.0)]), &truth());
        let r = acc.report();
        assert!(r.rmse.iter().all(|e| (e - 3.0).abs() < 1e-9), "{:?}", r.rmse);
        assert_eq!((r.min_ade, r.min_fde), (0.0, 0.0));
    }

    /// Errors of 3 and 4 m on two windows: RMSE = sqrt((9 + 16) / 2) = 3.536 m.
    #[test]
    fn rmse_is_the_root_of_the_mean_square() {
        let mut acc = Accumulator::default();
        acc.add(&prediction(&[(1.0, 3.0)]), &truth());
        acc.add(&prediction(&[(1.0, 4.0)]), &truth());
        assert!((acc.report().rmse[0] - 12.5f64.sqrt()).abs() < 1e-9);
    }

    /// A unit Gaussian centred on the truth: NLL = ln(2 pi) = 1.8379 nats.
    #[test]
    fn nll_of_an_exact_unit_gaussian() {
        let mut acc = Accumulator::default();
        acc.add(&prediction(&[(1.0, 0.0)]), &truth());
        assert!((acc.report().nll[2] - (2.0 * std::f64::consts::PI).ln()).abs() < 1e-9);
    }

    /// Vehicles with errors of 1 m and 3 m: the mean is inside the interval, and the interval
    /// lies within the smallest and largest vehicle's error.
    #[test]
    fn the_bootstrap_interval_brackets_the_estimate() {
        let groups: Vec<Accumulator> = (0..40)
            .map(|v| {
                let mut acc = Accumulator::default();
                acc.add(&prediction(&[(1.0, if v % 2 == 0 { 1.0 } else { 3.0 })]), &truth());
                acc
            })
            .collect();
        let mut all = Accumulator::default();
        groups.iter().for_each(|g| all.merge(g));
        let rmse = all.report().rmse[0];
        let (lo, hi) = bootstrap(&groups, 500, 1).rmse[0];
        assert!(lo < rmse && rmse < hi && lo >= 1.0 && hi <= 3.0, "{lo} < {rmse} < {hi}");
        assert_eq!(bootstrap(&groups, 200, 5), bootstrap(&groups, 200, 5), "seeded");
    }

    /// A future that ends after 12 steps counts at 1 and 2 s only, and not for minADE.
    #[test]
    fn partial_futures_count_only_where_they_reach() {
        let mut future = truth();
        for f in future.iter_mut().skip(12) {
            *f = None;
        }
        let mut acc = Accumulator::default();
        acc.add(&prediction(&[(1.0, 1.0)]), &future);
        let r = acc.report();
        assert!((r.rmse[1] - 1.0).abs() < 1e-9 && r.rmse[2].is_nan() && r.min_ade.is_nan());
    }
}
