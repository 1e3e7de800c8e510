//! `cogtraj data compare A B`: does generated traffic look like the road?
//!
//! Five distributions are drawn from every 5 Hz state of two datasets and set side by side, each
//! with its two-sample Kolmogorov-Smirnov distance (the largest gap between the two empirical
//! CDFs, 0 for the same distribution, 1 for disjoint ones):
//!
//! | quantity | of what |
//! | --- | --- |
//! | speed (m/s) | `v_s` of every state |
//! | acceleration (m/s²) | `a_s` of every state |
//! | time headway (s) | gap to the leader in the same lane (rear of the leader to the front of the vehicle) over `v_s`, for states with a leader within 150 m and `v_s` above 1 m/s, at most 10 s |
//! | lateral speed (m/s) | `v_d` of every state |
//! | lane changes (per vehicle-minute) | lane changes of each vehicle seen at least 10 s, over its time seen |

use std::collections::HashMap;
use std::fmt::Write as _;

use super::windows::{Dataset, STEP_S};

/// One quantity of a comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Longitudinal speed, m/s.
    Speed,
    /// Longitudinal acceleration, m/s².
    Acceleration,
    /// Time headway to the leader, seconds.
    Headway,
    /// Lateral speed, m/s.
    LateralSpeed,
    /// Lane changes per vehicle-minute.
    LaneChangeRate,
}

impl Quantity {
    /// Every quantity, in report order.
    pub const ALL: [Quantity; 5] =
        [Quantity::Speed, Quantity::Acceleration, Quantity::Headway, Quantity::LateralSpeed, Quantity::LaneChangeRate];

    /// Name and unit, for tables and axes.
    pub fn label(self) -> &'static str {
        match self {
            Quantity::Speed => "speed (m/s)",
            Quantity::Acceleration => "acceleration (m/s²)",
            Quantity::Headway => "time headway (s)",
            Quantity::LateralSpeed => "lateral speed (m/s)",
            Quantity::LaneChangeRate => "lane changes (per vehicle-minute)",
        }
    }

    /// The range the histograms show; values outside are counted in the end bins.
    pub fn plot_range(self) -> (f32, f32) {
        match self {
            Quantity::Speed => (0.0, 35.0),
            Quantity::Acceleration => (-4.0, 4.0),
            Quantity::Headway => (0.0, 6.0),
            Quantity::LateralSpeed => (-1.5, 1.5),
            Quantity::LaneChangeRate => (0.0, 3.0),
        }
    }
}

/// The samples of every [`Quantity`] of one dataset, each sorted ascending.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Samples {
    /// In [`Quantity::ALL`] order.
    pub values: [Vec<f32>; 5],
}

/// Headways are looked for up to this far ahead, metres.
const LEADER_RANGE_M: f32 = 150.0;
/// Vehicles seen for less than this do not give a lane-change rate, seconds.
const MIN_SEEN_S: f64 = 10.0;

impl Samples {
    /// Draws every quantity from `dataset`'s states.
    pub fn of(dataset: &Dataset) -> Samples {
        let mut v: [Vec<f32>; 5] = Default::default();
        for scenes in &dataset.scenes {
            let mut steps: HashMap<i64, Vec<(i32, f32, f32, f32)>> = HashMap::new();
            let mut per_vehicle: HashMap<u32, (usize, usize)> = HashMap::new();
            for agent in &scenes.agents {
                let changes = agent.states.windows(2).filter(|w| w[0].lane != w[1].lane).count();
                let seen = per_vehicle.entry(agent.vehicle).or_default();
                seen.0 += changes;
                seen.1 += agent.states.len();
                for (i, s) in agent.states.iter().enumerate() {
                    v[0].push(s.v_s);
                    v[1].push(s.a_s);
                    v[3].push(s.v_d);
                    steps.entry(agent.first_step + i as i64).or_default().push((s.lane, s.s, s.v_s, agent.length));
                }
            }
            for states in steps.values_mut() {
                states.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
                for pair in states.windows(2) {
                    let ((lane, s, v_s, length), (lane_ahead, s_ahead, _, length_ahead)) = (pair[0], pair[1]);
                    let gap = s_ahead - s - 0.5 * (length + length_ahead);
                    if lane == lane_ahead && gap < LEADER_RANGE_M && v_s > 1.0 {
                        let headway = gap.max(0.0) / v_s;
                        if headway <= 10.0 {
                            v[2].push(headway);
                        }
                    }
                }
            }
            for (changes, states) in per_vehicle.into_values() {
                let seen_s = states as f64 * STEP_S;
                if seen_s >= MIN_SEEN_S {
                    v[4].push((changes as f64 / (seen_s / 60.0)) as f32);
                }
            }
        }
        for values in &mut v {
            values.retain(|x| x.is_finite());
            values.sort_by(f32::total_cmp);
        }
        Samples { values: v }
    }

    /// The `q`-quantile of `quantity` (nearest rank), 0 when there are no samples.
    pub fn quantile(&self, quantity: Quantity, q: f64) -> f32 {
        nearest_rank(&self.values[quantity as usize], q)
    }

    /// The mean of `quantity`, 0 when there are no samples.
    pub fn mean(&self, quantity: Quantity) -> f64 {
        let v = &self.values[quantity as usize];
        v.iter().map(|&x| f64::from(x)).sum::<f64>() / v.len().max(1) as f64
    }
}

/// The `q`-quantile of the ascending `sorted` by nearest rank, 0 when it is empty.
pub fn nearest_rank(sorted: &[f32], q: f64) -> f32 {
    sorted.get(((sorted.len().max(1) - 1) as f64 * q).round() as usize).copied().unwrap_or(0.0)
}

/// Two-sample Kolmogorov-Smirnov statistic of two ascending samples: the largest absolute
/// difference of their empirical CDFs; 1 when either is empty.
pub fn ks_distance(a: &[f32], b: &[f32]) -> f64 {
    if a.is_empty() || b.is_empty() {
        return 1.0;
    }
    let (mut i, mut j, mut d) = (0usize, 0usize, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = if a[i] <= b[j] { a[i] } else { b[j] };
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / a.len() as f64 - j as f64 / b.len() as f64).abs());
    }
    d
}

/// Two datasets side by side.
#[derive(Debug, Clone)]
pub struct Comparison {
    /// What the first dataset is called in the report.
    pub name_a: String,
    /// What the second dataset is called.
    pub name_b: String,
    /// The first dataset's samples.
    pub a: Samples,
    /// The second's.
    pub b: Samples,
}

impl Comparison {
    /// The KS distance of `quantity`.
    pub fn ks(&self, quantity: Quantity) -> f64 {
        ks_distance(&self.a.values[quantity as usize], &self.b.values[quantity as usize])
    }

    /// A markdown table: p5 / p50 / p95 and mean of each side, and the KS distance.
    pub fn markdown(&self) -> String {
        let mut out = format!(
            "| quantity | {a}: p5 / p50 / p95 | mean | samples | {b}: p5 / p50 / p95 | mean | samples | KS distance |\n|{}\n",
            " --- |".repeat(8),
            a = self.name_a,
            b = self.name_b
        );
        for q in Quantity::ALL {
            let side = |s: &Samples| {
                format!(
                    "{:.2} / {:.2} / {:.2} | {:.2} | {}",
                    s.quantile(q, 0.05),
                    s.quantile(q, 0.5),
                    s.quantile(q, 0.95),
                    s.mean(q),
                    s.values[q as usize].len()
                )
            };
            let _ = writeln!(out, "| {} | {} | {} | {:.3} |", q.label(), side(&self.a), side(&self.b), self.ks(q));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Recording, Source, State, Track, TrackPoint};
    use cogtraj_proto::AgentKind;

    #[test]
    fn ks_is_zero_for_equal_samples_one_for_disjoint_and_the_cdf_gap_between() {
        let a = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(ks_distance(&a, &a), 0.0);
        assert_eq!(ks_distance(&a, &[5.0, 6.0]), 1.0);
        // F_a(2) = 0.5, F_b(2) = 0: the largest gap.
        assert!((ks_distance(&a, &[2.5, 3.5, 4.5, 5.5]) - 0.5).abs() < 1e-12);
        assert_eq!(ks_distance(&a, &[]), 1.0);
    }

    /// Two cars 30 m apart (rear to front 25.5 m) at 15 m/s: 1.7 s of headway; the follower
    /// changes lanes once in 20 s: 3 per minute.
    #[test]
    fn headway_and_lane_change_rate_come_from_the_states() {
        let track = |id: u32, s0: f32, change_at: Option<usize>| Track {
            id,
            kind: AgentKind::Human,
            profile: None,
            length: 4.5,
            width: 1.8,
            points: (0..=200)
                .map(|i| TrackPoint {
                    t: i as f64 * 0.1,
                    state: State {
                        s: s0 + 1.5 * i as f32,
                        v_s: 15.0,
                        lane: i32::from(change_at.is_some_and(|c| i >= c)),
                        ..State::default()
                    },
                })
                .collect(),
        };
        let recording = Recording {
            name: "r".into(),
            source: Source::Sumo,
            sample_rate_hz: 10.0,
            tracks: vec![track(1, 0.0, Some(150)), track(2, 30.0, None)],
        };
        let dataset = Dataset::build(&[recording], Default::default());
        let samples = Samples::of(&dataset);
        let headways = &samples.values[Quantity::Headway as usize];
        assert!(!headways.is_empty() && headways.iter().all(|h| (h - 1.7).abs() < 1e-3), "{headways:?}");
        let rates = &samples.values[Quantity::LaneChangeRate as usize];
        assert_eq!(rates.len(), 2);
        assert!((rates[0] - 0.0).abs() < 1e-6 && (rates[1] - 60.0 / 20.2).abs() < 1e-3, "{rates:?}");
        assert!((samples.quantile(Quantity::Speed, 0.5) - 15.0).abs() < 1e-4);
    }
}
