//! Windows: recordings resampled to 5 Hz, cut into 16 history + 25 future steps per target, with
//! the CS-LSTM neighbour grid and the 3 x 3 maneuver labels.
//!
//! Conventions (`MODEL.md`, "Sampling and windows"):
//! - Every recording is resampled onto one grid, `t = k * 0.2 s`, by linear interpolation between
//!   the two source samples around each grid time; a gap of more than 1.5 source periods ends a
//!   segment (the next samples start a new one). All agents of a recording share the grid, so a
//!   step index is a scene.
//! - A window is a target agent at a current step `c` with the 15 steps before it complete
//!   (history = 16 steps, 3 s) and at least [`DatasetSpec::min_future_steps`] of the 25 future
//!   steps; missing future steps are masked by [`Window::future_len`].
//! - Neighbour grid at the current step: 13 cells of 4.572 m along the road (+-29.7 m) by 3 lanes
//!   (left, own, right) around the target; in a cell holding several agents, the one nearest along
//!   the road is kept. Cell index = `row * 13 + column`, row 0 the left lane.
//! - Lateral maneuver: left / right when the lane 4 s (20 steps) after the current step, or the
//!   current lane against the lane 4 s before, differs (later change first); else keep.
//!   Longitudinal: the ratio of the mean future speed to the mean history speed (speeds below
//!   0.5 m/s count as 0.5): brake below 0.8, accelerate above 1.25, else normal.

use std::collections::HashMap;

use cogtraj_proto::AgentKind;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use super::State;
use super::split::{Split, in_quarter_subset, split_of};
use super::{DriverProfile, Recording, Source};

/// Seconds between two steps (5 Hz).
pub const STEP_S: f64 = 0.2;
/// Steps of history, the current one included (3 s).
pub const HISTORY: usize = 16;
/// Steps of future (5 s).
pub const FUTURE: usize = 25;
/// Longitudinal cells of the neighbour grid.
pub const GRID_COLUMNS: usize = 13;
/// Lane rows of the neighbour grid: left, own, right.
pub const GRID_ROWS: usize = 3;
/// Cells of the neighbour grid.
pub const GRID_CELLS: usize = GRID_COLUMNS * GRID_ROWS;
/// Length of one grid cell along the road, metres (15 ft).
pub const CELL_M: f32 = 4.572;
/// How far along the road an agent may be from the grid's centre and still fall in the grid,
/// metres, with a cell to spare for rounding: [`neighbour_grid`] never places an agent farther.
pub const GRID_REACH_M: f32 = (GRID_COLUMNS as f32 / 2.0 + 1.0) * CELL_M;
/// Steps looked ahead and back for a lane change (4 s).
const LANE_CHANGE_STEPS: usize = 20;

/// One contiguous stretch of one vehicle on the 5 Hz grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Agent {
    /// The vehicle's id in its recording (several segments of one vehicle share it).
    pub vehicle: u32,
    /// Who drives.
    pub kind: AgentKind,
    /// Driver model, where known.
    pub profile: Option<DriverProfile>,
    /// Length, m.
    pub length: f32,
    /// Width, m.
    pub width: f32,
    /// Grid step of `states[0]`.
    pub first_step: i64,
    /// One state per step.
    pub states: Vec<State>,
}

impl Agent {
    /// The state at grid step `step`, if the segment covers it.
    pub fn at(&self, step: i64) -> Option<&State> {
        usize::try_from(step - self.first_step).ok().and_then(|i| self.states.get(i))
    }
}

/// A recording on the 5 Hz grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenes {
    /// The recording's name.
    pub name: String,
    /// Its source.
    pub source: Source,
    /// Its agents (segments).
    pub agents: Vec<Agent>,
}

/// Resamples a recording onto the 5 Hz grid.
pub fn resample(recording: &Recording) -> Scenes {
    let max_gap = 1.5 / recording.sample_rate_hz;
    let mut agents = Vec::new();
    for track in &recording.tracks {
        let p = &track.points;
        let mut current: Option<Agent> = None;
        let (Some(first), Some(last)) = (p.first(), p.last()) else { continue };
        let mut i = 0;
        let mut k = (first.t / STEP_S - 1e-9).ceil() as i64;
        while (k as f64) * STEP_S <= last.t + 1e-9 {
            let t = k as f64 * STEP_S;
            while i + 1 < p.len() && p[i + 1].t <= t + 1e-9 {
                i += 1;
            }
            let state = if (p[i].t - t).abs() <= 1e-9 || i + 1 == p.len() {
                ((p[i].t - t).abs() <= 1e-6).then(|| p[i].state)
            } else if p[i + 1].t - p[i].t <= max_gap + 1e-9 {
                let w = ((t - p[i].t) / (p[i + 1].t - p[i].t)) as f32;
                Some(p[i].state.lerp(&p[i + 1].state, w))
            } else {
                None
            };
            match state {
                Some(state) => {
                    let agent = current.get_or_insert_with(|| Agent {
                        vehicle: track.id,
                        kind: track.kind,
                        profile: track.profile,
                        length: track.length,
                        width: track.width,
                        first_step: k,
                        states: Vec::new(),
                    });
                    agent.states.push(state);
                }
                None => agents.extend(current.take()),
            }
            k += 1;
        }
        agents.extend(current.take());
    }
    Scenes { name: recording.name.clone(), source: recording.source, agents }
}

/// How windows are cut.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct DatasetSpec {
    /// A window every this many steps of a target (the current step is a multiple of it).
    pub window_stride: u32,
    /// Fewest future steps a window needs (the rest are masked); at least 1 is always required.
    pub min_future_steps: u32,
    /// Seed of the vehicle split.
    pub split_seed: u64,
}

impl Default for DatasetSpec {
    fn default() -> Self {
        Self { window_stride: 2, min_future_steps: 5, split_seed: 2024 }
    }
}

/// Lateral maneuver of a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Lateral {
    /// No lane change within +-4 s.
    Keep,
    /// Changes to the lane on the left.
    Left,
    /// Changes to the lane on the right.
    Right,
}

/// Longitudinal maneuver of a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Longitudinal {
    /// Mean future speed within 0.8 to 1.25 of the mean history speed.
    Normal,
    /// Below 0.8.
    Brake,
    /// Above 1.25.
    Accelerate,
}

/// One training or evaluation sample: a target at a current step, with its neighbours.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Window {
    /// Index of the recording in [`Dataset::scenes`].
    pub recording: u32,
    /// Index of the target in the recording's agents.
    pub agent: u32,
    /// The current (last history) step on the grid.
    pub step: i64,
    /// Future steps present, 1..=25.
    pub future_len: u8,
    /// Lateral maneuver.
    pub lateral: Lateral,
    /// Longitudinal maneuver.
    pub longitudinal: Longitudinal,
    /// Neighbour grid `[row][column]`: agent index + 1 per cell, 0 for an empty cell.
    pub grid: [[u32; GRID_COLUMNS]; GRID_ROWS],
    /// The target vehicle's split.
    pub split: Split,
    /// Whether the target vehicle is in the 25 % training subset.
    pub quarter: bool,
}

impl Window {
    /// The occupied cells as (cell index `row * 13 + column`, agent index).
    pub fn neighbours(&self) -> impl Iterator<Item = (usize, u32)> + '_ {
        self.grid.iter().flatten().enumerate().filter(|(_, a)| **a != 0).map(|(cell, a)| (cell, a - 1))
    }

    /// The 3 x 3 maneuver class, `lateral * 3 + longitudinal` (0..9).
    pub fn maneuver(&self) -> usize {
        self.lateral as usize * 3 + self.longitudinal as usize
    }
}

/// Windows of one or more recordings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Dataset {
    /// How the windows were cut.
    pub spec: DatasetSpec,
    /// The resampled recordings.
    pub scenes: Vec<Scenes>,
    /// The windows.
    pub windows: Vec<Window>,
}

/// Which history steps a missing-data test set removes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Drop {
    steps: usize,
}

impl Drop {
    /// Most steps a drop may remove: more would reach the window's first step, leaving nothing
    /// to interpolate from.
    pub const MAX_STEPS: usize = 10;

    /// A drop of `steps` consecutive history steps, 1 to [`Drop::MAX_STEPS`].
    pub const fn new(steps: usize) -> Option<Drop> {
        if steps >= 1 && steps <= Self::MAX_STEPS { Some(Drop { steps }) } else { None }
    }

    /// Consecutive steps removed.
    pub const fn steps(&self) -> usize {
        self.steps
    }

    /// History indices removed (index 15 is the current step): `steps` consecutive steps around
    /// `t - 10` (index 5), starting at `5 - (steps - 1) / 2`. Drop 5 removes t-12 .. t-8 as in the
    /// paper; drop 3 removes t-11 .. t-9; drop 8 removes t-13 .. t-6.
    pub fn range(&self) -> std::ops::RangeInclusive<usize> {
        let start = 5 - (self.steps - 1) / 2;
        start..=start + self.steps - 1
    }
}

/// The test sets of the paper's protocol.
pub const TEST_SETS: [(&str, Option<Drop>); 4] = [
    ("complete", None),
    ("drop-3", Some(Drop { steps: 3 })),
    ("drop-5", Some(Drop { steps: 5 })),
    ("drop-8", Some(Drop { steps: 8 })),
];

impl Dataset {
    /// Cuts the windows of `recordings`, resampling each, in parallel.
    pub fn build(recordings: &[Recording], spec: DatasetSpec) -> Dataset {
        let scenes: Vec<Scenes> = recordings.par_iter().map(resample).collect();
        let per_recording: Vec<Vec<Window>> =
            scenes.par_iter().enumerate().map(|(r, s)| windows_of(r as u32, s, &spec)).collect();
        Dataset { spec, scenes, windows: per_recording.into_iter().flatten().collect() }
    }

    /// The windows of one split.
    pub fn split(&self, split: Split) -> impl Iterator<Item = &Window> {
        self.windows.iter().filter(move |w| w.split == split)
    }

    /// The target agent of a window.
    pub fn target(&self, window: &Window) -> &Agent {
        &self.scenes[window.recording as usize].agents[window.agent as usize]
    }

    /// The history of `agent` ending at `step` (16 states, oldest first), with the `drop` steps
    /// replaced by linear interpolation between the kept steps around them. `None` for steps the
    /// agent does not cover.
    pub fn history(&self, window: &Window, agent: u32, drop: Option<Drop>) -> [Option<State>; HISTORY] {
        let a = &self.scenes[window.recording as usize].agents[agent as usize];
        history_of(a, window.step, drop)
    }

    /// The future of the target (25 states; `None` past `future_len`).
    pub fn future(&self, window: &Window) -> [Option<State>; FUTURE] {
        let a = self.target(window);
        std::array::from_fn(|k| a.at(window.step + 1 + k as i64).copied())
    }
}

/// The history of `agent` ending at `step`, with `drop` filled by interpolation.
pub fn history_of(agent: &Agent, step: i64, drop: Option<Drop>) -> [Option<State>; HISTORY] {
    let mut h: [Option<State>; HISTORY] = std::array::from_fn(|i| agent.at(step - (HISTORY - 1 - i) as i64).copied());
    if let Some(drop) = drop {
        let range = drop.range();
        let (before, after) = (h[*range.start() - 1], h[*range.end() + 1]);
        for i in range.clone() {
            h[i] = match (before, after) {
                (Some(b), Some(a)) => {
                    let w = (i + 1 - range.start()) as f32 / (range.end() - range.start() + 2) as f32;
                    Some(b.lerp(&a, w))
                }
                _ => None,
            };
        }
    }
    h
}

fn windows_of(recording: u32, scenes: &Scenes, spec: &DatasetSpec) -> Vec<Window> {
    let stride = i64::from(spec.window_stride.max(1));
    // Who is where at each step, for the neighbour grid.
    let mut at_step: HashMap<i64, Vec<u32>> = HashMap::new();
    for (i, a) in scenes.agents.iter().enumerate() {
        for k in 0..a.states.len() as i64 {
            at_step.entry(a.first_step + k).or_default().push(i as u32);
        }
    }
    scenes
        .agents
        .par_iter()
        .enumerate()
        .flat_map_iter(|(i, a)| {
            let split = split_of(&scenes.name, a.vehicle, spec.split_seed);
            let quarter = in_quarter_subset(&scenes.name, a.vehicle, spec.split_seed);
            let n = a.states.len();
            let at_step = &at_step;
            ((HISTORY - 1)..n).filter_map(move |c| {
                let step = a.first_step + c as i64;
                let future_len = (n - 1 - c).min(FUTURE);
                if step.rem_euclid(stride) != 0 || future_len < (spec.min_future_steps as usize).max(1) {
                    return None;
                }
                Some(Window {
                    recording,
                    agent: i as u32,
                    step,
                    future_len: future_len as u8,
                    lateral: lateral(&a.states, c),
                    longitudinal: longitudinal(&a.states, c, future_len),
                    grid: grid_of(scenes, at_step.get(&step).map_or(&[][..], Vec::as_slice), i, step, &a.states[c]),
                    split,
                    quarter,
                })
            })
        })
        .collect()
}

/// The neighbour grid of agent `i` in state `me` at `step`, from the agents present then.
fn grid_of(scenes: &Scenes, present: &[u32], i: usize, step: i64, me: &State) -> [[u32; GRID_COLUMNS]; GRID_ROWS] {
    let others = present
        .iter()
        .filter(|&&j| j as usize != i)
        .filter_map(|&j| scenes.agents[j as usize].at(step).map(|s| (j + 1, s)));
    neighbour_grid(me, others).map(|row| row.map(|cell| cell.unwrap_or(0)))
}

/// The CS-LSTM neighbour grid around `me`: for each cell `[row][column]` the key of the agent
/// nearest along the road among `others` that fall in it (of two as near, the smaller key, so
/// the grid does not depend on the order of `others`). Rows are the lane to the left, the own
/// lane and the lane to the right; columns are 4.572 m long, centred on `me`. Used by the
/// offline windows and by the online feature cache alike (which passes only the agents near
/// `me`: [`GRID_REACH_M`]).
pub fn neighbour_grid<'a, K: Copy + Ord>(
    me: &State,
    others: impl Iterator<Item = (K, &'a State)>,
) -> [[Option<K>; GRID_COLUMNS]; GRID_ROWS] {
    let mut grid = [[None; GRID_COLUMNS]; GRID_ROWS];
    let mut nearest = [[f32::INFINITY; GRID_COLUMNS]; GRID_ROWS];
    for (key, other) in others {
        let row = match other.lane - me.lane {
            1 => 0,
            0 => 1,
            -1 => 2,
            _ => continue,
        };
        let offset = (other.s - me.s) / CELL_M + GRID_COLUMNS as f32 / 2.0;
        if !(0.0..GRID_COLUMNS as f32).contains(&offset) {
            continue;
        }
        // Truncation is the floor for an offset in [0, 13).
        let column = offset as usize;
        let gap = (other.s - me.s).abs();
        let (best, kept) = (nearest[row][column], grid[row][column]);
        if gap < best || (gap == best && kept.is_some_and(|k| key < k)) {
            nearest[row][column] = gap;
            grid[row][column] = Some(key);
        }
    }
    grid
}

fn lateral(states: &[State], c: usize) -> Lateral {
    let now = states[c].lane;
    let later = states[(c + LANE_CHANGE_STEPS).min(states.len() - 1)].lane;
    let earlier = states[c.saturating_sub(LANE_CHANGE_STEPS)].lane;
    if later != now {
        if later > now { Lateral::Left } else { Lateral::Right }
    } else if now != earlier {
        if now > earlier { Lateral::Left } else { Lateral::Right }
    } else {
        Lateral::Keep
    }
}

fn longitudinal(states: &[State], c: usize, future_len: usize) -> Longitudinal {
    let mean = |s: &[State]| s.iter().map(|x| x.v_s.max(0.5)).sum::<f32>() / s.len() as f32;
    let past = mean(&states[c + 1 - HISTORY..=c]);
    let future = mean(&states[c + 1..=c + future_len]);
    let ratio = future / past;
    if ratio < 0.8 {
        Longitudinal::Brake
    } else if ratio > 1.25 {
        Longitudinal::Accelerate
    } else {
        Longitudinal::Normal
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::{Track, TrackPoint};

    fn point(t: f64, s: f32, lane: i32) -> TrackPoint {
        TrackPoint { t, state: State { s, d: lane as f32 * 3.66, v_s: 20.0, lane, ..State::default() } }
    }

    fn track(id: u32, points: Vec<TrackPoint>) -> Track {
        Track { id, kind: AgentKind::Human, profile: None, length: 4.5, width: 1.8, points }
    }

    fn recording(tracks: Vec<Track>) -> Recording {
        Recording { name: "r".into(), source: Source::Sumo, sample_rate_hz: 10.0, tracks }
    }

    /// A car at 20 m/s sampled at 10 Hz from t = 0.05 s: the grid step at t = 0.2 s lies between
    /// the samples at 0.15 s and 0.25 s, so s = 20 * 0.2 = 4 m by interpolation.
    #[test]
    fn resampling_interpolates_onto_the_shared_grid() {
        let pts: Vec<TrackPoint> =
            (0..30).map(|k| point(0.05 + k as f64 * 0.1, 20.0 * (0.05 + k as f32 * 0.1), 0)).collect();
        let scenes = resample(&recording(vec![track(1, pts)]));
        let a = &scenes.agents[0];
        assert_eq!(a.first_step, 1);
        assert!((a.states[0].s - 4.0).abs() < 1e-4, "{}", a.states[0].s);
        assert_eq!(a.states.len(), 14, "t = 0.2 .. 2.8 s");
    }

    #[test]
    fn a_gap_splits_a_track_into_segments() {
        let mut pts: Vec<TrackPoint> = (0..10).map(|k| point(k as f64 * 0.1, k as f32, 0)).collect();
        pts.extend((20..30).map(|k| point(k as f64 * 0.1, k as f32, 0)));
        let scenes = resample(&recording(vec![track(1, pts)]));
        assert_eq!(scenes.agents.len(), 2);
        assert_eq!(scenes.agents[1].first_step, 10);
    }

    /// Two cars in adjacent lanes 10 m apart: the left one sits in row 0, column
    /// floor(10 / 4.572 + 6.5) = 8, so cell 8; seen from it the other is in row 2, column
    /// floor(-10 / 4.572 + 6.5) = 4, cell 2 * 13 + 4 = 30.
    #[test]
    fn neighbours_land_in_their_grid_cells() {
        let t =
            |id, s0: f32, lane| track(id, (0..60).map(|k| point(k as f64 * 0.1, s0 + 2.0 * k as f32, lane)).collect());
        let ds = Dataset::build(
            &[recording(vec![t(1, 0.0, 0), t(2, 10.0, 1)])],
            DatasetSpec { window_stride: 1, ..DatasetSpec::default() },
        );
        let w1 = ds.windows.iter().find(|w| ds.target(w).vehicle == 1).unwrap();
        assert_eq!(w1.neighbours().map(|(cell, _)| cell).collect::<Vec<_>>(), [8]);
        let w2 = ds.windows.iter().find(|w| ds.target(w).vehicle == 2).unwrap();
        assert_eq!(w2.neighbours().map(|(cell, _)| cell).collect::<Vec<_>>(), [30]);
        // 60 samples at 10 Hz = 30 steps at 5 Hz; current steps 15 ..= 29 - 5 need 16 history
        // and 5 future steps.
        assert_eq!(ds.windows.len(), 2 * 10);
        assert!(ds.windows.iter().all(|w| w.lateral == Lateral::Keep && w.longitudinal == Longitudinal::Normal));
    }

    #[test]
    fn a_lane_change_to_the_left_is_labelled_left() {
        // Lane 0 until t = 5 s (step 25), lane 1 after.
        let pts: Vec<TrackPoint> =
            (0..200).map(|k| point(k as f64 * 0.1, 2.0 * k as f32, i32::from(k >= 50))).collect();
        let ds = Dataset::build(
            &[recording(vec![track(1, pts)])],
            DatasetSpec { window_stride: 1, ..DatasetSpec::default() },
        );
        let at = |step| ds.windows.iter().find(|w| w.step == step).unwrap().lateral;
        assert_eq!(at(15), Lateral::Left, "change 10 steps ahead");
        assert_eq!(at(44), Lateral::Left, "change 19 steps behind");
        assert_eq!(at(46), Lateral::Keep, "change 21 steps behind");
    }

    /// Speeds 20 m/s over the history and 10 m/s after: ratio 0.5, braking.
    #[test]
    fn slowing_to_half_speed_is_braking() {
        let mut states = vec![State { v_s: 20.0, ..State::default() }; 16];
        states.extend(vec![State { v_s: 10.0, ..State::default() }; 25]);
        assert_eq!(longitudinal(&states, 15, 25), Longitudinal::Brake);
        let states = vec![State { v_s: 0.0, ..State::default() }; 41];
        assert_eq!(longitudinal(&states, 15, 25), Longitudinal::Normal, "standing still is not braking");
    }

    /// Drop 5 removes indices 3..=7 (t-12 .. t-8); s grows by 1 m a step, so interpolating
    /// between indices 2 and 8 gives the original values back.
    #[test]
    fn dropped_steps_are_filled_by_linear_interpolation() {
        assert_eq!(Drop { steps: 5 }.range(), 3..=7);
        assert_eq!(Drop { steps: 3 }.range(), 4..=6);
        assert_eq!(Drop { steps: 8 }.range(), 2..=9);
        assert_eq!(Drop::new(10).map(|d| d.range()), Some(1..=10));
        assert!(Drop::new(0).is_none() && Drop::new(11).is_none());
        let agent = Agent {
            vehicle: 1,
            kind: AgentKind::Human,
            profile: None,
            length: 4.5,
            width: 1.8,
            first_step: 0,
            states: (0..16)
                .map(|k| State { s: k as f32, lane: if k == 5 { 9 } else { 0 }, ..State::default() })
                .collect(),
        };
        let h = history_of(&agent, 15, Some(Drop { steps: 5 }));
        for (i, state) in h.iter().enumerate() {
            let s = state.unwrap();
            assert!((s.s - i as f32).abs() < 1e-5, "{i}: {}", s.s);
        }
        assert_eq!(h[5].unwrap().lane, 0, "the dropped step's lane comes from the kept neighbours");
    }
}
