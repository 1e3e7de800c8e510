//! `cogtraj data stats`: what a dataset holds.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use super::split::Split;
use super::windows::{Dataset, Lateral};

/// A summary of a [`Dataset`].
#[derive(Debug, Clone, PartialEq)]
pub struct Stats {
    /// Recordings.
    pub recordings: usize,
    /// Distinct vehicles (recording, id).
    pub vehicles: usize,
    /// Windows per split, in [`Split::ALL`] order.
    pub windows: [usize; 3],
    /// Windows of the 25 % training subset.
    pub quarter_windows: usize,
    /// Share of windows whose lateral maneuver is a lane change.
    pub lane_change_window_share: f64,
    /// Share of vehicles that change lanes at least once.
    pub lane_change_vehicle_share: f64,
    /// Longitudinal speed percentiles p5, p50, p95 over all 5 Hz states, m/s.
    pub speed_p5_p50_p95: [f32; 3],
    /// Share of vehicles per kind.
    pub kinds: BTreeMap<String, f64>,
    /// Share of vehicles per driver profile ("unknown" where the source does not say).
    pub profiles: BTreeMap<String, f64>,
    /// Vehicles found in more than one split (must be 0).
    pub vehicles_in_two_splits: usize,
}

impl Stats {
    /// Summarises `dataset`.
    pub fn of(dataset: &Dataset) -> Stats {
        let mut vehicles: BTreeMap<(u32, u32), (String, String, bool)> = BTreeMap::new();
        let mut speeds = Vec::new();
        for (r, scenes) in dataset.scenes.iter().enumerate() {
            for a in &scenes.agents {
                let changes = a.states.windows(2).any(|w| w[0].lane != w[1].lane);
                let entry = vehicles.entry((r as u32, a.vehicle)).or_insert_with(|| {
                    (
                        format!("{:?}", a.kind).to_lowercase(),
                        a.profile.map_or("unknown".into(), |p| format!("{p:?}").to_lowercase()),
                        false,
                    )
                });
                entry.2 |= changes;
                speeds.extend(a.states.iter().map(|s| s.v_s));
            }
        }
        let mut splits_of: BTreeMap<(u32, u32), BTreeSet<Split>> = BTreeMap::new();
        let mut windows = [0usize; 3];
        let mut lane_changes = 0usize;
        for w in &dataset.windows {
            windows[w.split as usize] += 1;
            lane_changes += usize::from(w.lateral != Lateral::Keep);
            let vehicle = dataset.target(w).vehicle;
            splits_of.entry((w.recording, vehicle)).or_default().insert(w.split);
        }
        speeds.sort_by(f32::total_cmp);
        let pct = |q: f64| super::compare::nearest_rank(&speeds, q);
        let n = vehicles.len().max(1) as f64;
        let share = |key: fn(&(String, String, bool)) -> &String| {
            let mut m = BTreeMap::new();
            for v in vehicles.values() {
                *m.entry(key(v).clone()).or_insert(0.0) += 1.0 / n;
            }
            m
        };
        Stats {
            recordings: dataset.scenes.len(),
            vehicles: vehicles.len(),
            windows,
            quarter_windows: dataset.windows.iter().filter(|w| w.split == Split::Train && w.quarter).count(),
            lane_change_window_share: lane_changes as f64 / dataset.windows.len().max(1) as f64,
            lane_change_vehicle_share: vehicles.values().filter(|v| v.2).count() as f64 / n,
            speed_p5_p50_p95: [pct(0.05), pct(0.5), pct(0.95)],
            kinds: share(|v| &v.0),
            profiles: share(|v| &v.1),
            vehicles_in_two_splits: splits_of.values().filter(|s| s.len() > 1).count(),
        }
    }
}

impl fmt::Display for Stats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [train, val, test] = self.windows;
        writeln!(f, "recordings            {}", self.recordings)?;
        writeln!(f, "vehicles              {}", self.vehicles)?;
        writeln!(
            f,
            "windows               {} (train {train}, validation {val}, test {test}; 25 % train subset {})",
            train + val + test,
            self.quarter_windows
        )?;
        writeln!(
            f,
            "lane changes          {:.1} % of windows, {:.1} % of vehicles",
            100.0 * self.lane_change_window_share,
            100.0 * self.lane_change_vehicle_share
        )?;
        let [p5, p50, p95] = self.speed_p5_p50_p95;
        writeln!(f, "speed (m/s)           p5 {p5:.1}, p50 {p50:.1}, p95 {p95:.1}")?;
        let list = |m: &BTreeMap<String, f64>| {
            m.iter().map(|(k, v)| format!("{k} {:.1} %", 100.0 * v)).collect::<Vec<_>>().join(", ")
        };
        writeln!(f, "kinds                 {}", list(&self.kinds))?;
        writeln!(f, "driver profiles       {}", list(&self.profiles))?;
        write!(f, "vehicles in 2 splits  {}", self.vehicles_in_two_splits)
    }
}
