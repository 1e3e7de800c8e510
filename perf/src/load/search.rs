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

/// Finds the highest frame rate in `[low, high]` that meets `goal`: doubling from `low` until a
/// rate fails, then bisection in log space until the bracket is within 10 %, at most `probes`
/// runs in all.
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
    let mut rate = low;
    while out.probes.len() < probes {
        let result = run(&Dimension::Rate.apply(base, rate))?;
        let met = goal.met_by(&result);
        out.probes.push((rate, result));
        if met {
            out.sustainable_hz = Some(rate);
        } else {
            out.failed_hz = Some(rate);
        }
        rate = match (out.sustainable_hz, out.failed_hz) {
            (Some(ok), None) if ok >= high => break,
            (Some(ok), None) => (ok * 2.0).min(high),
            (None, Some(_)) => break,
            (Some(ok), Some(bad)) if bad / ok <= 1.1 => break,
            (Some(ok), Some(bad)) => (ok * bad).sqrt().round(),
            (None, None) => unreachable!("every probe sets one"),
        };
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::load::LatencySummary;
    use crate::load::run::PathFigures;

    fn fake(config: &LoadConfig, p99_us: f64) -> RunResult {
        let latency = LatencySummary {
            name: "x".into(),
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

    #[test]
    fn a_failing_lowest_rate_ends_the_search() {
        let goal = CapacityGoal { p99_budget_ms: 1.0, max_loss: 0.0 };
        let c = capacity(&LoadConfig::default(), goal, (10.0, 1000.0), 12, |c| Ok(fake(c, 5_000.0))).unwrap();
        assert_eq!((c.sustainable_hz, c.failed_hz, c.probes.len()), (None, Some(10.0), 1));
    }
}
