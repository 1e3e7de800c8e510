//! Windows built per second: resampling to 5 Hz, cutting windows, filling the neighbour grid and
//! labelling maneuvers, on synthetic highway recordings (4 recordings of 120 s, 40 vehicles at
//! 10 Hz). Runs once on one thread and once on all threads, so the ratio shows how well the
//! build uses the machine's cores. Best of 5 per configuration.

use std::collections::BTreeMap;
use std::time::Instant;

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::data::windows::{Dataset, DatasetSpec};
use cogtraj_models::data::{Recording, Source, State, Track, TrackPoint};

fn recording(seed: u64) -> Recording {
    let mut scene = HighwayScene::new(HighwayConfig { seed, ..HighwayConfig::default() });
    let mut tracks: BTreeMap<u32, Track> = BTreeMap::new();
    for k in 0..1200 {
        scene.step(0.1);
        for a in scene.agents() {
            let track = tracks.entry(a.id).or_insert_with(|| Track {
                id: a.id,
                kind: a.agent_kind().unwrap_or(cogtraj_proto::AgentKind::Unknown),
                profile: None,
                length: a.length,
                width: a.width,
                points: Vec::new(),
            });
            track.points.push(TrackPoint { t: k as f64 * 0.1, state: State::from(a) });
        }
    }
    Recording {
        name: format!("synthetic-{seed}"),
        source: Source::Sumo,
        sample_rate_hz: 10.0,
        tracks: tracks.into_values().collect(),
    }
}

fn best_of(runs: usize, f: impl Fn() -> usize) -> (usize, f64) {
    let mut best = f64::INFINITY;
    let mut windows = 0;
    for _ in 0..runs {
        let t = Instant::now();
        windows = f();
        best = best.min(t.elapsed().as_secs_f64());
    }
    (windows, best)
}

fn main() {
    let recordings: Vec<Recording> = (1..=4).map(recording).collect();
    let spec = DatasetSpec { window_stride: 1, ..DatasetSpec::default() };
    let build = || Dataset::build(&recordings, spec).windows.len();
    let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().expect("a thread pool");
    let (windows, single) = best_of(5, || one.install(build));
    let (_, all) = best_of(5, build);
    println!("windows built per second, {windows} windows from 4 synthetic recordings (best of 5):");
    println!("  1 thread:  {:>10.0} windows/s ({:.1} ms)", windows as f64 / single, single * 1e3);
    println!(
        "  {} threads: {:>10.0} windows/s ({:.1} ms), {:.2}x the single thread",
        rayon::current_num_threads(),
        windows as f64 / all,
        all * 1e3,
        single / all
    );
}
