//! Runs the engine on one frame again and again, for profilers (`perf record`):
//! `cargo run --release -p cogtraj-perf --example engine_loop -- [f32|int8] [TARGETS] [SECONDS]
//! [PAUSE_MS] [THREADS]` (defaults: int8, 64 targets of a 100-vehicle highway, 10 s, no pause
//! between passes, one thread; the shipped weights, or the directory in `COGTRAJ_WEIGHTS`). A
//! pause shows what a server idle between frames pays: each pass is timed alone and the median
//! and 90th percentile printed.

use std::time::{Duration, Instant};

use cogtraj_models::engine::{Engine, Precision};
use cogtraj_models::net::input::Sample;
use cogtraj_perf::highway_windows;
use cogtraj_proto::TargetPrediction;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let precision = if args.first().is_some_and(|a| a == "f32") { Precision::F32 } else { Precision::Int8 };
    let targets: usize = args.get(1).map_or(Ok(64), |a| a.parse())?;
    let seconds: f64 = args.get(2).map_or(Ok(10.0), |a| a.parse())?;
    let pause = Duration::from_millis(args.get(3).map_or(Ok(0), |a| a.parse())?);
    let threads: usize = args.get(4).map_or(Ok(1), |a| a.parse())?;
    let vehicles = targets.max(100) as u32;
    let samples = highway_windows(vehicles, vehicles as f32 * 3.2)?;
    let samples = &samples[..targets];
    let ids: Vec<u32> = samples.iter().map(|s| s.vehicles[0]).collect();
    let refs: Vec<&Sample> = samples.iter().collect();
    let dir = std::env::var_os("COGTRAJ_WEIGHTS")
        .map_or_else(|| cogtraj_proto::package_dir!().join("../models/weights/cognitive"), std::path::PathBuf::from);
    let mut engine = Engine::load(&dir, precision)?.with_threads(threads);
    let mut out = vec![TargetPrediction::default(); targets];
    let start = Instant::now();
    let mut times = Vec::new();
    while start.elapsed() < Duration::from_secs_f64(seconds) {
        let t = Instant::now();
        engine.forward(&refs, &ids, &mut out);
        times.push(t.elapsed().as_secs_f64() * 1e3);
        std::thread::sleep(pause);
    }
    times.sort_by(f64::total_cmp);
    let at = |q: f64| times[((times.len() - 1) as f64 * q) as usize];
    println!("{} forward passes: median {:.3} ms, p90 {:.3} ms", times.len(), at(0.5), at(0.9));
    Ok(())
}
