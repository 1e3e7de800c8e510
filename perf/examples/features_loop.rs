//! Runs the server's features stage on a highway again and again, for profilers (`perf record`):
//! `cargo run --release -p cogtraj-perf --example features_loop -- [AGENTS] [TARGETS] [STEPS]
//! [PAUSE_MS] [THREADS] [ROAD_M] [REHEARSE_US]` (defaults: 100 agents on 600 m of the demo's
//! highway, 64 targets, 2,000 steps of 5 Hz, one 10 Hz frame in between each, no pause between
//! frames, two threads, 6 m of road per agent, no rehearsal; 256 agents on 600 m is the
//! benches' jam). A pause shows what a server idle between frames pays (its helper asleep, its
//! caches cooled), and `REHEARSE_US` what rehearsing the last step for that long just before
//! each step frame wins back (`cogtraj_models::rehearse_step`, as the server does by default);
//! one thread (the shared helper held here) measures the work itself, which this noisy host
//! repeats to within a few per cent where two threads vary by tens. The threads are pinned as
//! the server pins them by default. It prints the median and 99th percentile of the step
//! frames' stage and of its update (the 5 Hz step's graph, centralities and rings, before the
//! windows), microseconds.

use std::time::Instant;

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::cognitive::Backend;
use cogtraj_models::data::windows::State;
use cogtraj_models::engine::Precision;
use cogtraj_models::features::stream::{STEP_NS, StreamFeatures};
use cogtraj_models::{CognitivePredictor, Frame, Predictor, Scene, rehearse_step};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let agents: u32 = args.first().map_or(Ok(100), |a| a.parse())?;
    let targets: usize = args.get(1).map_or(Ok(64), |a| a.parse())?;
    let steps: usize = args.get(2).map_or(Ok(2000), |a| a.parse())?;
    let pause = std::time::Duration::from_millis(args.get(3).map_or(Ok(0), |a| a.parse())?);
    let threads: usize = args.get(4).map_or(Ok(2), |a| a.parse())?;
    // The demo's density: 6 m of road per vehicle.
    let road_length: f32 = args.get(5).map_or(Ok(6.0 * agents as f32), |a| a.parse())?;
    let rehearsal = std::time::Duration::from_micros(args.get(6).map_or(Ok(0), |a| a.parse())?);
    // Holding the shared helper makes the stage run both halves of its work on this thread.
    let _one_thread = if threads == 1 { cogtraj_models::helper::shared() } else { None };
    if let Some(cpus) = cogtraj_server::config::ServerConfig::default().cpus {
        cogtraj_models::helper::pin_helpers_to(Some(cpus.helpers));
        cogtraj_models::helper::pin_current_thread(cpus.frame_loop)?;
    }
    let weights = cogtraj_proto::package_dir!().join("../models/weights/cognitive");
    let mut predictor = CognitivePredictor::load(&weights, Backend::Engine, Precision::Int8)?;
    let config = HighwayConfig { vehicles: agents, road_length, ..HighwayConfig::default() };
    let mut highway = HighwayScene::new(config);
    let mut scene = Scene::new(agents as usize);
    let frame_ns = STEP_NS / 2;
    let mut stream = StreamFeatures::new(frame_ns).with_capacity(agents as usize);
    let (mut states, mut ids, mut times, mut updates) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..2 * steps as u64 {
        std::thread::sleep(pause);
        let t_ns = 10 * STEP_NS + k * frame_ns;
        if !rehearsal.is_zero() && stream.reaches_step(t_ns) {
            let until = Instant::now() + rehearsal;
            while Instant::now() < until {
                rehearse_step(&mut predictor, &mut stream, 0, &scene, &ids);
            }
        }
        highway.step(0.1);
        scene.observe(t_ns, highway.agents());
        ids.clear();
        ids.extend(highway.agents().map(|a| a.id).take(targets));
        let t = Instant::now();
        states.clear();
        states.extend(highway.agents().map(|a| (a.id, State::from(a))));
        let new_steps = stream.observe(t_ns, &states)?;
        let update = t.elapsed().as_secs_f64() * 1e6;
        let frame = Frame { stream_id: 0, scene: &scene, targets: &ids, features: Some(stream.features()), new_steps };
        predictor.update_features(&frame)?;
        if k >= 40 && new_steps > 0 {
            times.push(t.elapsed().as_secs_f64() * 1e6);
            updates.push(update);
        }
    }
    let at = |v: &mut Vec<f64>, q: f64| {
        v.sort_by(f64::total_cmp);
        v[((q * v.len() as f64) as usize).min(v.len() - 1)]
    };
    let (p50, p99) = (at(&mut times, 0.5), at(&mut times, 0.99));
    let (u50, u99) = (at(&mut updates, 0.5), at(&mut updates, 0.99));
    println!(
        "{agents} agents, {targets} targets: stage p50 {p50:.0} us, p99 {p99:.0} us; the update p50 {u50:.0} us, p99 {u99:.0} us"
    );
    Ok(())
}
