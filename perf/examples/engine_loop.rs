//! Runs the engine on one frame again and again, for profilers (`perf record`):
//! `cargo run --release -p cogtraj-perf --example engine_loop -- [f32|int8] [TARGETS] [SECONDS]`
//! (defaults: int8, 64 targets of a 100-vehicle highway, 10 s).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::data::windows::{FUTURE, State};
use cogtraj_models::engine::{Engine, Precision};
use cogtraj_models::features::online::OnlineFeatures;
use cogtraj_models::net::input::Sample;
use cogtraj_proto::TargetPrediction;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let precision = if args.first().is_some_and(|a| a == "f32") { Precision::F32 } else { Precision::Int8 };
    let targets: usize = args.get(1).map_or(Ok(64), |a| a.parse())?;
    let seconds: f64 = args.get(2).map_or(Ok(10.0), |a| a.parse())?;
    let vehicles = targets.max(100) as u32;
    let mut scene = HighwayScene::new(HighwayConfig {
        vehicles,
        lanes: 5,
        road_length: vehicles as f32 * 3.2,
        ..HighwayConfig::default()
    });
    let mut online = OnlineFeatures::new();
    for step in 0..20i64 {
        scene.step(0.2);
        let frame: Vec<(u32, State)> = scene.agents().map(|a| (a.id, State::from(a))).collect();
        online.observe(step, &frame)?;
    }
    let ids: Vec<u32> = scene.agents().map(|a| a.id).take(targets).collect();
    let samples: Vec<Sample> = ids
        .iter()
        .map(|&id| Ok(Sample::new(&online.window(id)?, &online.history(id), &[None; FUTURE], 0)))
        .collect::<anyhow::Result<_>>()?;
    let refs: Vec<&Sample> = samples.iter().collect();
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../models/weights/cognitive");
    let mut engine = Engine::load(&dir, precision)?;
    let mut out = vec![TargetPrediction::default(); targets];
    let (start, mut runs) = (Instant::now(), 0u64);
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        engine.forward(&refs, &ids, &mut out);
        runs += 1;
    }
    println!("{runs} forward passes, {:.3} ms each", start.elapsed().as_secs_f64() * 1e3 / runs as f64);
    Ok(())
}
