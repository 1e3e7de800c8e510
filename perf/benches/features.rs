//! The server's features stage, and the work inside it, for 50 to 256 agents.
//!
//! The demo's synthetic highway (4 lanes, 6 m of road per vehicle as in the demo's 100 agents on
//! 600 m, so 8 to 12 neighbours within the 30 m radius; and the demo's 256 agents on its 600 m,
//! a jam) sends frames at 10 Hz, every other one completing a 5 Hz step. Per frame, after 40
//! frames of warm-up:
//! - stage: what the server times as its features stage, [`StreamFeatures::observe`] then the
//!   cognitive predictor's `update_features` (each target's network input and scores) for 64
//!   targets (all agents when fewer), p50, p99 and the slowest over 1,000 step frames (the
//!   others cost only the frame's copy; of 60, as measured until 2026-12-20, the nearest-rank
//!   p99 was the slowest);
//! - the same stage with every agent a target, over 100 step frames (p99: the slowest but one);
//! - inside a step, over 60 steps:
//!   medians of the scene graph (built and laid out), closeness and betweenness,
//!   eigenvector, power and Katz; the whole update (the centralities and the rings);
//! - from scratch: a new cache fed the 18 steps of a window, the cost the incremental update
//!   avoids.
//!
//! The threads are pinned as the server pins them by default (`cpus = []`: this one and the
//! helpers on the last two CPUs).

use std::time::Instant;

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::cognitive::Backend;
use cogtraj_models::data::windows::State;
use cogtraj_models::engine::Precision;
use cogtraj_models::features::behaviour::{REACH, scene_edges_into};
use cogtraj_models::features::centrality::{Analysis, Scratch};
use cogtraj_models::features::online::OnlineFeatures;
use cogtraj_models::features::stream::{STEP_NS, StreamFeatures};
use cogtraj_models::{CognitivePredictor, Frame, Predictor, Scene};

const WARM_UP: usize = 40;
/// Step frames measured for the stage with 64 targets: enough for the 99th percentile to be
/// the tenth slowest rather than the slowest.
const STEP_FRAMES: usize = 1000;
/// Step frames measured with every agent a target (up to 256 targets, milliseconds each).
const STEP_FRAMES_ALL: usize = 100;
/// Steps measured inside the update.
const STEPS_INSIDE: usize = 60;
const FRAME_NS: u64 = STEP_NS / 2;

/// The value at `q` (0 to 1) of `v`, microseconds, nearest rank.
fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1]
}

fn micros(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e6
}

/// Stage p50, p99 and slowest over `step_frames` step frames with `targets` targets per frame,
/// microseconds.
fn stage(predictor: &mut CognitivePredictor, config: HighwayConfig, targets: usize, step_frames: usize) -> [f64; 3] {
    let mut highway = HighwayScene::new(config);
    let mut scene = Scene::new(config.vehicles as usize);
    let mut stream = StreamFeatures::new(FRAME_NS).with_capacity(config.vehicles as usize);
    let mut states = Vec::new();
    let mut times = Vec::new();
    for k in 0..(WARM_UP + 2 * step_frames) as u64 {
        highway.step(0.1);
        let t_ns = 10 * STEP_NS + k * FRAME_NS;
        scene.observe(t_ns, highway.agents());
        let ids: Vec<u32> = highway.agents().map(|a| a.id).take(targets).collect();
        let t = Instant::now();
        states.clear();
        states.extend(highway.agents().map(|a| (a.id, State::from(a))));
        let new_steps = stream.observe(t_ns, &states).expect("finite states, time forward");
        let frame = Frame { stream_id: 0, scene: &scene, targets: &ids, features: Some(stream.features()), new_steps };
        predictor.update_features(&frame).expect("features");
        let elapsed = micros(t);
        if k as usize >= WARM_UP && new_steps > 0 {
            times.push(elapsed);
        }
    }
    [0.5, 0.99, 1.0].map(|q| quantile(&mut times, q))
}

/// Medians inside a 5 Hz step: graph, closeness and betweenness, eigenvector, power and Katz,
/// the whole update, from scratch; microseconds.
fn inside(config: HighwayConfig) -> [f64; 6] {
    let mut highway = HighwayScene::new(config);
    let mut online = OnlineFeatures::with_capacity(config.vehicles as usize);
    let mut recent = std::collections::VecDeque::new();
    let mut parts: [Vec<f64>; 6] = Default::default();
    // The buffers a feature cache keeps from step to step.
    let (mut graph, mut degree, mut analysis, mut scratch) =
        (Vec::new(), Vec::new(), Analysis::default(), Scratch::default());
    let mut measures: [Vec<f64>; 5] = Default::default();
    for step in 0..(WARM_UP + STEPS_INSIDE) as i64 {
        highway.step(0.2);
        let mut f: Vec<(u32, State)> = highway.agents().map(|a| (a.id, State::from(a))).collect();
        f.sort_by_key(|(id, _)| *id);
        recent.push_back((step, f.clone()));
        if recent.len() > 18 {
            recent.pop_front();
        }
        measures.iter_mut().for_each(|m| m.resize(f.len(), 0.0));
        let [closeness, betweenness, eigen, power, katz] = &mut measures;
        let t = Instant::now();
        scene_edges_into(&f, &mut graph, &mut degree).expect("finite states");
        analysis.lay_out_edges(f.len(), &graph);
        let t_graph = micros(t);
        let t = Instant::now();
        analysis.closeness_betweenness_into(REACH.path_cutoff_m, &mut scratch, closeness, betweenness);
        let t_paths = micros(t);
        let t = Instant::now();
        analysis.eigenvector_into(REACH.walk_steps, &mut scratch, eigen);
        let t_eigen = micros(t);
        let t = Instant::now();
        analysis.power_into(&mut scratch, power);
        analysis.katz_into(REACH.katz_alpha, REACH.katz_steps, &mut scratch, katz);
        let t_spectral = micros(t);
        std::hint::black_box(&measures);
        let t = Instant::now();
        online.observe(step, &f).expect("finite states");
        let t_update = micros(t);
        let t = Instant::now();
        let mut fresh = OnlineFeatures::new();
        for (s, frame) in &recent {
            fresh.observe(*s, frame).expect("finite states");
        }
        std::hint::black_box(&fresh);
        let t_scratch = micros(t);
        if step as usize >= WARM_UP {
            for (part, t) in parts.iter_mut().zip([t_graph, t_paths, t_eigen, t_spectral, t_update, t_scratch]) {
                part.push(t);
            }
        }
    }
    parts.map(|mut p| quantile(&mut p, 0.5))
}

fn main() {
    // Pinned as the server pins its threads by default.
    if let Some(cpus) = cogtraj_server::config::ServerConfig::default().cpus {
        cogtraj_models::helper::pin_helpers_to(Some(cpus.helpers));
        cogtraj_models::helper::pin_current_thread(cpus.frame_loop).expect("an allowed CPU");
    }
    let weights = cogtraj_proto::package_dir!().join("../models/weights/cognitive");
    let mut predictor = CognitivePredictor::load(&weights, Backend::Engine, Precision::Int8).expect("shipped weights");
    println!("features stage per step frame (10 Hz frames, 5 Hz steps), microseconds");
    println!(
        "{:>14} {:>9} {:>9} {:>9} {:>9} {:>9} | {:>7} {:>7} {:>7} {:>8} {:>7} {:>8}",
        "agents",
        "64 p50",
        "64 p99",
        "64 max",
        "all p50",
        "all p99",
        "graph",
        "paths",
        "eigen",
        "pow+katz",
        "update",
        "scratch"
    );
    let demo = |vehicles: u32, road_length: f32| HighwayConfig { vehicles, road_length, ..HighwayConfig::default() };
    let scenes = [(50, 300.0), (100, 600.0), (200, 1200.0), (256, 1536.0), (256, 600.0)];
    for (agents, road) in scenes {
        let config = demo(agents, road);
        let [p50, p99, max] = stage(&mut predictor, config, 64, STEP_FRAMES);
        let [all50, all99, _] = stage(&mut predictor, config, agents as usize, STEP_FRAMES_ALL);
        let [graph, paths, eigen, spectral, update, scratch] = inside(config);
        let label = format!("{agents} on {road:.0} m");
        println!(
            "{label:>14} {p50:>9.0} {p99:>9.0} {max:>9.0} {all50:>9.0} {all99:>9.0} | {graph:>7.0} {paths:>7.0} {eigen:>7.0} {spectral:>8.0} {update:>7.0} {scratch:>8.0}"
        );
    }
}
