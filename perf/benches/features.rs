//! The feature engine per frame, incremental against from scratch, for 50, 100, 200 and 256 agents.
//!
//! A synthetic 5-lane highway (about 40 m between vehicles of a lane, so 5 to 8 neighbours
//! within the 30 m radius) is stepped at 5 Hz. Per frame, measured over 40 frames after 20 of
//! warm-up, median reported:
//! - update: `OnlineFeatures::observe`, the step's graph and the per-agent rings;
//! - windows: assembling the window features of every agent as a target;
//! - from scratch: a new cache fed the last 18 frames (rebuilding every step's graph of the
//!   16-step windows and the two before them), then the same windows.

use std::collections::VecDeque;
use std::time::Instant;

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::data::windows::State;
use cogtraj_models::features::online::OnlineFeatures;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn frame(scene: &HighwayScene) -> Vec<(u32, State)> {
    scene.agents().map(|a| (a.id, State::from(a))).collect()
}

fn main() {
    println!("feature engine per frame, microseconds (median of 40 frames)");
    println!("{:>7} {:>10} {:>10} {:>8} {:>10}", "agents", "update", "rebuild", "ratio", "windows");
    for agents in [50u32, 100, 200, 256] {
        let mut scene = HighwayScene::new(HighwayConfig {
            vehicles: agents,
            lanes: 5,
            road_length: agents as f32 * 8.0,
            ..HighwayConfig::default()
        });
        let mut online = OnlineFeatures::new();
        let mut recent: VecDeque<(i64, Vec<(u32, State)>)> = VecDeque::new();
        let (mut update, mut windows, mut scratch) = (Vec::new(), Vec::new(), Vec::new());
        for step in 0..60i64 {
            scene.step(0.2);
            let f = frame(&scene);
            recent.push_back((step, f.clone()));
            if recent.len() > 18 {
                recent.pop_front();
            }
            let t = Instant::now();
            online.observe(step, &f).expect("finite states");
            let t_update = t.elapsed().as_secs_f64();
            let t = Instant::now();
            for (id, _) in &f {
                std::hint::black_box(online.window(*id).expect("target present"));
            }
            let t_windows = t.elapsed().as_secs_f64();
            let t = Instant::now();
            let mut fresh = OnlineFeatures::new();
            for (s, frame) in &recent {
                fresh.observe(*s, frame).expect("finite states");
            }
            let t_scratch = t.elapsed().as_secs_f64();
            std::hint::black_box(&fresh);
            if step >= 20 {
                update.push(t_update * 1e6);
                windows.push(t_windows * 1e6);
                scratch.push(t_scratch * 1e6);
            }
        }
        let (u, w, s) = (median(update), median(windows), median(scratch));
        println!("{agents:>7} {u:>10.1} {s:>10.1} {:>7.1}x {w:>10.1}", s / u);
    }
}
