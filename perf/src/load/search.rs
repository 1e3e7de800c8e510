//! Sweeps over one dimension of the load, and the capacity search.

use serde::{Deserialize, Serialize};

use super::run::{LoadConfig, RunResult};

/// The dimension a sweep varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
pub enum Dimension {
    /// Agents per frame.
    Agents,
    /// Frames per second per stream.
    Rate,
    /// Perception streams.
    Streams,
    /// zenoh subscribers.
    Subscribers,
}

impl Dimension {
    /// The name in reports and axis labels.
    pub fn label(self) -> &'static str {
        match self {
            Self::Agents => "agents per frame",
            Self::Rate => "frames/s per stream",
            Self::Streams => "streams",
            Self::Subscribers => "zenoh subscribers",
        }
    }

    /// `base` with this dimension set to `value`.
    pub fn apply(self, base: &LoadConfig, value: f64) -> LoadConfig {
        let mut c = base.clone();
        match self {
            Self::Agents => {
                c.agents = value as usize;
                c.targets = c.targets.min(c.agents);
            }
            Self::Rate => c.rate_hz = value,
            Self::Streams => c.streams = value as u32,
            Self::Subscribers => c.subscribers = value as usize,
        }
        c
    }
}

/// A sweep: the runs of one dimension's values.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Sweep {
    /// What varied.
    pub dimension: Dimension,
    /// The values, in run order.
    pub values: Vec<f64>,
    /// One run per value.
    pub runs: Vec<RunResult>,
}

/// What the capacity search looks for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CapacityGoal {
    /// Highest p99 at the planner, ms.
    pub p99_budget_ms: f64,
    /// Highest share of frames lost on any path.
    pub max_loss: f64,
}

impl CapacityGoal {
    /// Whether a run meets the goal (an invalid run does not: the load was not delivered).
    pub fn met_by(&self, run: &RunResult) -> bool {
        run.valid && run.loss_share() <= self.max_loss && run.planner().latency.p99_us <= self.p99_budget_ms * 1e3
    }
}

/// The capacity search's result: every probe, and the highest rate that met the goal.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Capacity {
    /// The goal.
    pub goal: CapacityGoal,
    /// Frame rates probed, with the run of each, in probe order.
    pub probes: Vec<(f64, RunResult)>,
    /// The highest rate that met the goal (None: not even the lowest).
    pub sustainable_hz: Option<f64>,
    /// The lowest rate that failed it (None: not even the highest probed).
    pub failed_hz: Option<f64>,
}

/// Finds the highest frame rate in `[low, high]` that meets `goal`, in at most `probes` runs:
/// every doubling from `low` up to `high` first, then bisection in log space between the highest
/// rate that met the goal and the next probed rate above it that did not, until they are within
/// 10 %.
///
/// Latency is not monotonic in the rate here: at low rates half the frames carry a 5 Hz network
/// step, at high rates few do, so a p99 can fail at 10 frames/s and pass at 100. The search
/// therefore does not stop at the first failure.
///
/// # Errors
/// The first run that could not be made at all (not one that missed the goal).
pub fn capacity(
    base: &LoadConfig,
    goal: CapacityGoal,
    (low, high): (f64, f64),
    probes: usize,
    mut run: impl FnMut(&LoadConfig) -> anyhow::Result<RunResult>,
) -> anyhow::Result<Capacity> {
    let mut out = Capacity { goal, probes: Vec::new(), sustainable_hz: None, failed_hz: None };
    let mut probe = |rate: f64, out: &mut Capacity| -> anyhow::Result<bool> {
        let result = run(&Dimension::Rate.apply(base, rate))?;
        let met = goal.met_by(&result);
        out.probes.push((rate, result));
        Ok(met)
    };
    let mut rate = low;
    loop {
        if out.probes.len() >= probes {
            break;
        }
        probe(rate, &mut out)?;
        if rate >= high {
            break;
        }
        rate = (rate * 2.0).min(high);
    }
    loop {
        // The bracket: the highest rate that met the goal, and the lowest failing one above it.
        let ok = out
            .probes
            .iter()
            .filter(|p| goal.met_by(&p.1))
            .map(|p| p.0)
            .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.max(r))));
        let bad = out
            .probes
            .iter()
            .filter(|p| !goal.met_by(&p.1) && ok.is_none_or(|ok| p.0 > ok))
            .map(|p| p.0)
            .fold(None, |m: Option<f64>, r| Some(m.map_or(r, |m| m.min(r))));
        out.sustainable_hz = ok;
        out.failed_hz = bad;
        let (Some(ok), Some(bad)) = (ok, bad) else { break };
        let next = (ok * bad).sqrt().round();
        if bad / ok <= 1.1 || out.probes.len() >= probes || next <= ok || next >= bad {
            break;
        }
        probe(next, &mut out)?;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::load::StageSummary;
    use crate::load::run::PathFigures;

    fn fake(config: &LoadConfig, p99_us: f64) -> RunResult {
        let latency = StageSummary {
            stage: "x".into(),
            count: 10,
            p50_us: 1.0,
            p90_us: 1.0,
            p99_us,
            p999_us: p99_us,
            max_us: p99_us,
        };
        RunResult {
            config: config.clone(),
            valid: true,
            invalid_reason: None,
            sent: 10,
            send_failures: 0,
            send_lateness: latency.clone(),
            late_send_share: 0.0,
            paths: vec![PathFigures {
                path: "shm".into(),
                answered: 10,
                lost: 0,
                late: 0,
                out_of_order: 0,
                duplicates: 0,
                latency,
            }],
            stages: Vec::new(),
            server: None,
            harness_cores: 0.0,
            server_cores: 0.0,
            host_steal: None,
            trace: Vec::new(),
            distribution: Vec::new(),
        }
    }

    /// A server whose p99 crosses 10 ms at 300 frames/s: the search brackets it within 10 %.
    #[test]
    fn the_search_brackets_the_highest_rate_meeting_the_goal() {
        let goal = CapacityGoal { p99_budget_ms: 10.0, max_loss: 0.001 };
        let c = capacity(&LoadConfig::default(), goal, (10.0, 1000.0), 12, |c| {
            Ok(fake(c, if c.rate_hz <= 300.0 { 5_000.0 } else { 20_000.0 }))
        })
        .unwrap();
        let (ok, bad) = (c.sustainable_hz.unwrap(), c.failed_hz.unwrap());
        assert!(ok <= 300.0 && bad > 300.0 && bad / ok <= 1.1, "{ok} {bad}");
        assert!(c.probes.len() <= 12);
    }

    /// A p99 that fails at the lowest rate and passes above it (the step frames' share falls
    /// with the rate): the search goes on past the first failure.
    #[test]
    fn a_failing_lowest_rate_does_not_end_the_search() {
        let goal = CapacityGoal { p99_budget_ms: 10.0, max_loss: 0.0 };
        let c = capacity(&LoadConfig::default(), goal, (10.0, 1000.0), 12, |c| {
            Ok(fake(c, if c.rate_hz < 15.0 || c.rate_hz > 300.0 { 20_000.0 } else { 5_000.0 }))
        })
        .unwrap();
        let (ok, bad) = (c.sustainable_hz.unwrap(), c.failed_hz.unwrap());
        assert!(ok <= 300.0 && bad > 300.0 && bad / ok <= 1.1, "{ok} {bad}");
    }

    #[test]
    fn a_goal_never_met_says_so() {
        let goal = CapacityGoal { p99_budget_ms: 1.0, max_loss: 0.0 };
        let c = capacity(&LoadConfig::default(), goal, (10.0, 1000.0), 12, |c| Ok(fake(c, 5_000.0))).unwrap();
        assert_eq!((c.sustainable_hz, c.failed_hz), (None, Some(10.0)));
        assert_eq!(c.probes.len(), 8, "10, 20, ..., 640, 1000");
    }
}
