//! The offline/online equality check shared by the tests that run it on different data.
#![allow(dead_code)] // each test file uses part of it

use std::collections::HashMap;
use std::path::PathBuf;

use cogtraj_models::data::windows::{Dataset, Drop, HISTORY, State, Window};
use cogtraj_models::data::{Recording, Source, Track, TrackPoint};
use cogtraj_models::features::offline::OfflineFeatures;
use cogtraj_models::features::online::OnlineFeatures;

/// What a replay compared.
#[derive(Debug, Default)]
pub struct Comparison {
    /// Windows compared.
    pub windows: usize,
    /// Largest absolute difference seen.
    pub max_abs_diff: f32,
}

/// Replays every recording of `dataset` step by step through [`OnlineFeatures`] and compares
/// each window's online features with the offline ones. With `drop`, the frames of the drop
/// steps of every `gap_every`-th window's history are withheld from the online path (perception
/// missed them), and those windows are compared with the offline drop-k features; windows whose
/// history a withheld frame touches otherwise are skipped.
pub fn replay(dataset: &Dataset, drop: Option<(Drop, usize)>) -> Comparison {
    let offline = OfflineFeatures::new(dataset);
    let mut out = Comparison::default();
    for (r, scenes) in dataset.scenes.iter().enumerate() {
        let windows: Vec<&Window> = dataset.windows.iter().filter(|w| w.recording as usize == r).collect();
        // Windows with gaps, and the frames withheld for them.
        let mut gapped: HashMap<i64, Drop> = HashMap::new();
        let mut withheld: Vec<i64> = Vec::new();
        if let Some((d, every)) = drop {
            let mut steps: Vec<i64> = windows.iter().map(|w| w.step).collect();
            steps.sort_unstable();
            steps.dedup();
            let mut last_end = i64::MIN;
            for &step in steps.iter().step_by(every.max(1)) {
                let start = step - (HISTORY as i64 - 1) + *d.range().start() as i64;
                if start - 2 <= last_end {
                    continue;
                }
                gapped.insert(step, d);
                withheld.extend(start..=step - (HISTORY as i64 - 1) + *d.range().end() as i64);
                last_end = step;
            }
        }
        let touched = |w: &Window| withheld.iter().any(|&s| s > w.step - 18 && s <= w.step);
        let mut by_step: HashMap<i64, Vec<&Window>> = HashMap::new();
        for w in &windows {
            by_step.entry(w.step).or_default().push(w);
        }
        let (first, last) = scenes.agents.iter().fold((i64::MAX, i64::MIN), |(f, l), a| {
            (f.min(a.first_step), l.max(a.first_step + a.states.len() as i64 - 1))
        });
        let mut online = OnlineFeatures::new();
        for step in first..=last {
            if withheld.contains(&step) {
                continue;
            }
            let frame: Vec<(u32, State)> =
                scenes.agents.iter().filter_map(|a| a.at(step).map(|s| (a.vehicle, *s))).collect();
            online.observe(step, &frame).expect("online observe");
            for w in by_step.get(&step).into_iter().flatten() {
                let d = gapped.get(&w.step).copied();
                if d.is_none() && touched(w) {
                    continue;
                }
                let vehicle = scenes.agents[w.agent as usize].vehicle;
                let on = online.window(vehicle).expect("online window");
                let off = offline.window(w, d).expect("offline window");
                out.max_abs_diff = out.max_abs_diff.max(on.max_abs_diff(&off));
                out.windows += 1;
            }
        }
    }
    out
}

/// The real NGSIM US-101 CommonRoad files beside the project's checkout, if they are there (a
/// user's fresh clone has none: the caller then skips, saying so).
pub fn shared_commonroad() -> Option<PathBuf> {
    let dir = cogtraj_proto::package_dir!().join("../../shared/data/ngsim-us101-commonroad");
    if dir.is_dir() {
        Some(dir)
    } else {
        eprintln!("skipped: {} is not here (it exists only beside the project's own checkout)", dir.display());
        None
    }
}

/// Six lanes of traffic at 10 Hz for 40 s with lane changes and speed waves.
pub fn synthetic() -> Recording {
    let mut tracks = Vec::new();
    for id in 0..36u32 {
        let lane0 = (id % 6) as i32;
        let s0 = (id / 6) as f32 * 22.0 + lane0 as f32 * 3.0;
        let points = (0..400)
            .map(|k| {
                let t = k as f64 * 0.1;
                let v = 20.0 + 3.0 * ((t as f32) * 0.3 + id as f32).sin();
                let change = id % 5 == 0 && t > 15.0;
                let lane = if change && t > 17.0 { (lane0 + 1).min(5) } else { lane0 };
                let d = lane0 as f32 * 3.66 + if change { ((t as f32 - 15.0) / 4.0).min(1.0) * 3.66 } else { 0.0 };
                TrackPoint {
                    t,
                    state: State {
                        s: s0 + 20.0 * t as f32 + 5.0 * ((t as f32) * 0.2).sin(),
                        d,
                        v_s: v,
                        v_d: if change { 0.9 } else { 0.0 },
                        a_s: 0.9 * ((t as f32) * 0.3).cos(),
                        a_d: 0.0,
                        lane,
                    },
                }
            })
            .collect();
        tracks.push(Track {
            id: id + 100,
            kind: cogtraj_proto::AgentKind::Human,
            profile: None,
            length: 4.5,
            width: 1.8,
            points,
        });
    }
    Recording { name: "synthetic".into(), source: Source::Sumo, sample_rate_hz: 10.0, tracks }
}
