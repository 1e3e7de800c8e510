//! Runs the engine on one frame again and again, for profilers (`perf record`):
//! `cargo run --release -p cogtraj-perf --example engine_loop -- [f32|int8] [TARGETS] [SECONDS]
//! [PAUSE_MS] [THREADS] [plain|cached|ahead]` (defaults: int8, 64 targets of a 100-vehicle
//! highway, 10 s, no pause between passes, one thread, plain; the shipped weights, or the
//! directory in `COGTRAJ_WEIGHTS`). A pause shows what a server idle between frames pays: each
//! pass is timed alone and the median, 90th percentile and fastest printed (the fastest is
//! what a noisy host disturbs least).
//!
//! `cached` serves the scene's consecutive 5 Hz steps as a server does, the past steps'
//! projections kept (`Engine::forward_cached`); `ahead` also runs the next step's recurrences
//! ahead between passes (`Engine::prepare`, timed apart). Both cycle through 60 steps, so one
//! pass in 60 starts over without a cache. The threads are pinned as the server pins them (the
//! last two CPUs this process may use); `COGTRAJ_NO_PIN` set (to anything) leaves them to the OS.
//! `COGTRAJ_ISA` (`avx512-vnni`, `avx2` or `portable`) runs the kernels of that instruction set
//! instead of the best one detected, to compare them on one machine. The share of the time the
//! CPUs wanted that the host stole meanwhile (hypervisor steal) is printed with the times.

use std::time::{Duration, Instant};

use cogtraj_models::engine::{Engine, Isa, Precision, ProjectionCache};
use cogtraj_models::net::input::Sample;
use cogtraj_perf::load::{HostTicks, steal_percent};
use cogtraj_perf::{highway_frames, server_cpus};
use cogtraj_proto::TargetPrediction;

/// Steps a served run cycles through.
const STEPS: usize = 60;

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let precision = if args.first().is_some_and(|a| a == "f32") { Precision::F32 } else { Precision::Int8 };
    let targets: usize = args.get(1).map_or(Ok(64), |a| a.parse())?;
    let seconds: f64 = args.get(2).map_or(Ok(10.0), |a| a.parse())?;
    let pause = Duration::from_millis(args.get(3).map_or(Ok(0), |a| a.parse())?);
    let threads: usize = args.get(4).map_or(Ok(1), |a| a.parse())?;
    let mode = args.get(5).map_or("plain", String::as_str);
    let (cached, ahead) = match mode {
        "plain" => (false, false),
        "cached" => (true, false),
        "ahead" => (true, true),
        other => anyhow::bail!("mode {other}: plain, cached or ahead"),
    };
    let vehicles = targets.max(100) as u32;
    let frames = highway_frames(vehicles, vehicles as f32 * 3.2, if cached { STEPS } else { 1 })?;
    let frames: Vec<(Vec<&Sample>, Vec<u32>)> = frames
        .iter()
        .map(|f| (f[..targets].iter().collect::<Vec<_>>(), f[..targets].iter().map(|s| s.vehicles[0]).collect()))
        .collect();
    let dir = std::env::var_os("COGTRAJ_WEIGHTS")
        .map_or_else(|| cogtraj_proto::package_dir!().join("../models/weights/cognitive"), std::path::PathBuf::from);
    if let (Some((frame_loop, helpers)), None) = (server_cpus(), std::env::var_os("COGTRAJ_NO_PIN")) {
        cogtraj_models::helper::pin_helpers_to(Some(helpers));
        cogtraj_models::helper::pin_current_thread(frame_loop)?;
    }
    let isa = match std::env::var("COGTRAJ_ISA") {
        Ok(name) => Isa::available()
            .into_iter()
            .find(|isa| isa.name() == name)
            .ok_or_else(|| anyhow::anyhow!("COGTRAJ_ISA {name}: not one of this CPU's {:?}", Isa::available()))?,
        Err(_) => Isa::detect(),
    };
    let mut engine = Engine::load_with(&dir, precision, isa)?.with_threads(threads);
    let mut cache = ProjectionCache::new();
    let mut out = vec![TargetPrediction::default(); targets];
    let start = Instant::now();
    let host_before = HostTicks::now();
    let (mut times, mut prepares) = (Vec::new(), Vec::new());
    // At least one pass, however short the time given.
    for (refs, ids) in frames.iter().cycle() {
        let t = Instant::now();
        if cached {
            engine.forward_cached(&mut cache, refs, ids, &mut out);
        } else {
            engine.forward(refs, ids, &mut out);
        }
        times.push(t.elapsed().as_secs_f64() * 1e3);
        if ahead {
            let t = Instant::now();
            engine.prepare(&mut cache);
            prepares.push(t.elapsed().as_secs_f64() * 1e3);
        }
        std::thread::sleep(pause);
        if start.elapsed() >= Duration::from_secs_f64(seconds) {
            break;
        }
    }
    let steal = HostTicks::steal_since(host_before);
    let summary = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() - 1) as f64 * q) as usize];
        (v.len(), at(0.0), at(0.5), at(0.9))
    };
    let (n, fastest, median, p90) = summary(times);
    println!(
        "{n} forward passes ({mode}, {}): median {median:.3} ms, p90 {p90:.3} ms, fastest {fastest:.3} ms; \
         host steal {}",
        isa.name(),
        steal_percent(steal)
    );
    if ahead {
        let (_, fastest, median, p90) = summary(prepares);
        println!("prepare between passes: median {median:.3} ms, p90 {p90:.3} ms, fastest {fastest:.3} ms");
    }
    Ok(())
}
