//! The cognitive network per frame on burn-f32, engine-f32 and engine-int8, in one run.
//!
//! Scenes: a synthetic 5-lane highway of 100 vehicles (for 1, 16 and 64 targets) and one of 256
//! (for 128 and 256 targets), stepped at 5 Hz through the server's `OnlineFeatures` for 20
//! steps; each target's window is built once, outside the timing. Timed: the network alone,
//! from the windows to the wire form (burn: batch building, forward, conversion; engine:
//! packing, forward), median of 25 runs after 3 of warm-up, one thread; the engine's runs on a
//! thread pinned as the server pins its frame loop, the helper as it pins its helpers (burn's
//! on the unpinned main thread, with its own pool). "Cached": the engine as
//! the server runs it, each run on the next 5 Hz step of the scene with the input projections
//! of past steps kept from the step before (`Engine::forward_cached`). "Ahead": the same, with
//! the next step's recurrences run ahead before each timed run (`Engine::prepare`, as the
//! server does between frames; the prepare is timed apart, its own column). Also: the
//! multiply-accumulates the engine counted, the rate it achieved, and the peak of the same
//! kernels on a large well-shaped product (`2048 x 128 x 128`) on the engine's pinned thread,
//! right before and right after the one-thread runs (the rates against the higher), for each
//! precision, and the
//! share of the time the CPUs wanted that the host took away during the engine's and burn's
//! runs (hypervisor steal, `/proc/stat`: on a shared guest, how much of a figure is the
//! neighbours').
//! Weights: `models/weights/cognitive` or the directory in `COGTRAJ_WEIGHTS`.
//!
//! Then the server end to end with the shipped model (engine-int8, the server's default) at 100
//! agents and 64 targets, 10 and 100 frames/s, through the load harness ([`cogtraj_perf::load`],
//! this package's `cogtraj-perf serve` as the server): 4 s of warm-up, 10 s measured, latency at
//! the planner against each frame's intended send time (coordinated omission corrected), and
//! the per-stage times of the same frames from their set headers; with the server's threads
//! pinned (its default), pinned without rehearsing each step before its frame at 10 frames/s
//! (`--rehearse-us 0`), pinned without running ahead (`--run-ahead false`), and not pinned
//! (`--cpus -1`). `COGTRAJ_BENCH_NO_SERVER=1` skips this part.

use std::path::PathBuf;
use std::time::Instant;

use burn::tensor::Device;
use cogtraj_models::engine::kernels::{f32 as kf32, int8};
use cogtraj_models::engine::{Engine, Isa, Precision, ProjectionCache};
use cogtraj_models::net::input::{Batch, Sample};
use cogtraj_models::net::to_predictions;
use cogtraj_models::weights;
use cogtraj_perf::highway_frames;
use cogtraj_perf::load::run::{LoadConfig, ServerCommand, run};
use cogtraj_perf::load::traffic::TrafficSource;
use cogtraj_perf::load::{steal_percent, with_steal};
use cogtraj_proto::TargetPrediction;

const RUNS: usize = 25;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn time(mut f: impl FnMut()) -> f64 {
    let mut times = Vec::with_capacity(RUNS);
    for k in 0..RUNS + 3 {
        let t = Instant::now();
        f();
        if k >= 3 {
            times.push(t.elapsed().as_secs_f64());
        }
    }
    median(times)
}

/// Multiply-accumulates per second of the kernels on a `2048 x 128 x 128` product.
fn peak(isa: Isa, precision: Precision) -> f64 {
    let (m, k, n) = (2048, 128, 128);
    let x: Vec<f32> = (0..m * k).map(|i| ((i * 37 % 101) as f32 - 50.0) / 50.0).collect();
    let w: Vec<f32> = (0..k * n).map(|i| ((i * 53 % 97) as f32 - 48.0) / 48.0).collect();
    let mut out = vec![0f32; m * n];
    let seconds = match precision {
        Precision::F32 => time(|| kf32::matmul(isa, &x, k, &w, None, &mut out)),
        Precision::Int8 => {
            let q = int8::QuantWeights::new(&w, None, k, n);
            let (mut rows, mut scales, mut acc) = (vec![0i8; m * k], vec![0f32; m], vec![0i32; m * n]);
            time(|| {
                int8::quantize_rows(isa, &x, k, &mut rows, &mut scales);
                int8::matmul(isa, &rows, &scales, &q, &mut out, &mut acc);
            })
        }
    };
    (m * k * n) as f64 / seconds
}

fn main() -> anyhow::Result<()> {
    let dir = std::env::var_os("COGTRAJ_WEIGHTS")
        .map_or_else(|| cogtraj_proto::package_dir!().join("../models/weights/cognitive"), PathBuf::from);
    let device = Device::flex();
    let (network, card) = weights::load(&dir, &device)?;
    let cpus = cogtraj_perf::server_cpus();
    cogtraj_models::helper::pin_helpers_to(cpus.map(|(_, helpers)| helpers));
    let mut f32_engine = Engine::load(&dir, Precision::F32)?;
    let mut int8_engine = Engine::load(&dir, Precision::Int8)?;
    let mut f32_two = Engine::load(&dir, Precision::F32)?.with_threads(2);
    let mut int8_two = Engine::load(&dir, Precision::Int8)?.with_threads(2);
    let isa = f32_engine.isa();
    // The first step for the runs without a cache; the next ones, a step per run, for the cache.
    let (small_steps, large_steps) = (highway_frames(100, 320.0, RUNS + 4)?, highway_frames(256, 820.0, RUNS + 4)?);
    let (small, large) = (&small_steps[0], &large_steps[0]);
    println!("network {} ({}); engine kernels on {}, one thread", card.name, dir.display(), isa.name());
    let cases = [(1, small), (16, small), (64, small), (128, large), (256, large)];
    let steps = [&small_steps, &small_steps, &small_steps, &large_steps, &large_steps];
    // Each implementation over every case before the next: burn and the two-thread engine leave
    // rayon's workers spinning for a while, which would slow a one-thread run right after them.
    let measure = |engine: &mut Engine| -> Vec<(f64, f64)> {
        cases
            .iter()
            .map(|(targets, samples)| {
                let chunk: Vec<&Sample> = samples[..*targets].iter().collect();
                let ids: Vec<u32> = chunk.iter().map(|s| s.vehicles[0]).collect();
                let mut out = vec![TargetPrediction::default(); *targets];
                let seconds = time(|| engine.forward(&chunk, &ids, &mut out));
                (seconds, engine.macs() as f64)
            })
            .collect()
    };
    // A fresh cache per case, primed on the first step; each run then serves the next step,
    // after running its recurrences ahead when `ahead` (that prepare timed apart). Returns the
    // median frame, the mean multiply-accumulates of a frame and the median prepare.
    let measure_cached = |engine: &mut Engine, ahead: bool| -> Vec<(f64, f64, f64)> {
        cases
            .iter()
            .zip(steps)
            .map(|((targets, _), steps)| {
                let frame = |k: usize| -> (Vec<&Sample>, Vec<u32>) {
                    let chunk: Vec<&Sample> = steps[k][..*targets].iter().collect();
                    let ids = chunk.iter().map(|s| s.vehicles[0]).collect();
                    (chunk, ids)
                };
                let mut cache = ProjectionCache::new();
                let mut out = vec![TargetPrediction::default(); *targets];
                let (chunk, ids) = frame(0);
                engine.forward_cached(&mut cache, &chunk, &ids, &mut out);
                let (mut frames, mut prepares, mut macs) = (Vec::new(), Vec::new(), 0.0);
                for k in 1..=RUNS + 3 {
                    let t = Instant::now();
                    if ahead {
                        engine.prepare(&mut cache);
                    }
                    let prepared = t.elapsed().as_secs_f64();
                    let (chunk, ids) = frame(k);
                    let t = Instant::now();
                    engine.forward_cached(&mut cache, &chunk, &ids, &mut out);
                    let seconds = t.elapsed().as_secs_f64();
                    if k > 3 {
                        frames.push(seconds);
                        prepares.push(prepared);
                        macs += engine.macs() as f64;
                    }
                }
                (median(frames), macs / RUNS as f64, median(prepares))
            })
            .collect()
    };
    let (engine_runs, engine_steal) = with_steal(|| {
        std::thread::scope(|scope| {
            let runs = scope.spawn(|| {
                if let Some((frame_loop, _)) = cpus {
                    cogtraj_models::helper::pin_current_thread(frame_loop)?;
                }
                // The kernels' peak on this thread right before and after the one-thread runs.
                let peaks = || [peak(isa, Precision::F32), peak(isa, Precision::Int8)];
                let before = peaks();
                let (f32_1, int8_1) = (measure(&mut f32_engine), measure(&mut int8_engine));
                let after = peaks();
                let (f32_2, int8_2) = (measure(&mut f32_two), measure(&mut int8_two));
                let (f32_c, int8_c) = (measure_cached(&mut f32_two, false), measure_cached(&mut int8_two, false));
                let (f32_a, int8_a) = (measure_cached(&mut f32_two, true), measure_cached(&mut int8_two, true));
                anyhow::Ok(([before, after], f32_1, int8_1, f32_2, int8_2, f32_c, int8_c, f32_a, int8_a))
            });
            runs.join().map_err(|_| anyhow::anyhow!("the engine's runs panicked"))?
        })
    });
    let ([before, after], f32_1, int8_1, f32_2, int8_2, f32_c, int8_c, f32_a, int8_a) = engine_runs?;
    // Against the higher of the two: on a shared host a slow spell lowers a peak measured in it.
    let peaks = [before[0].max(after[0]), before[1].max(after[1])];
    println!(
        "kernel peak (2048 x 128 x 128) before / after the one-thread runs: f32 {:.1} / {:.1} G MAC/s, int8 {:.1} / {:.1} G MAC/s (rates below: of the higher)\n",
        before[0] / 1e9,
        after[0] / 1e9,
        before[1] / 1e9,
        after[1] / 1e9
    );
    println!(
        "| scene | targets | agents/window | burn-f32 ms | engine-f32 ms | engine-int8 ms | f32, 2 threads | int8, 2 threads | f32 cached, 2 threads | int8 cached, 2 threads | f32 ahead, 2 threads | int8 ahead, 2 threads | int8 prepare, 2 threads | burn / int8 (best whole pass) | M MAC/target | cached | f32 G MAC/s (of peak) | int8 G MAC/s (of peak) |"
    );
    println!(
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    );
    let (burn, burn_steal) = with_steal(|| {
        cases
            .iter()
            .map(|(targets, samples)| {
                let chunk: Vec<&Sample> = samples[..*targets].iter().collect();
                let ids: Vec<u32> = chunk.iter().map(|s| s.vehicles[0]).collect();
                let zeros = vec![[0f32; 2]; *targets];
                time(|| {
                    let output = network.forward(&Batch::new(&chunk, &card.scale, &device));
                    std::hint::black_box(to_predictions(&output, &zeros, &ids));
                })
            })
            .collect::<Vec<f64>>()
    });
    for (k, (targets, samples)) in cases.iter().enumerate() {
        let agents = samples[..*targets].iter().map(|s| s.agents).sum::<usize>() as f64 / *targets as f64;
        let macs = f32_1[k].1;
        let rate = |seconds: f64| macs / seconds;
        let best_int8 = int8_1[k].0.min(int8_2[k].0).min(int8_c[k].0);
        println!(
            "| {} agents | {targets} | {agents:.1} | {:.2} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.0}x | {:.2} | {:.2} | {:.1} ({:.0} %) | {:.1} ({:.0} %) |",
            samples.len(),
            burn[k] * 1e3,
            f32_1[k].0 * 1e3,
            int8_1[k].0 * 1e3,
            f32_2[k].0 * 1e3,
            int8_2[k].0 * 1e3,
            f32_c[k].0 * 1e3,
            int8_c[k].0 * 1e3,
            f32_a[k].0 * 1e3,
            int8_a[k].0 * 1e3,
            int8_a[k].2 * 1e3,
            burn[k] / best_int8,
            macs / *targets as f64 / 1e6,
            int8_c[k].1 / *targets as f64 / 1e6,
            rate(f32_1[k].0) / 1e9,
            100.0 * rate(f32_1[k].0) / peaks[0],
            rate(int8_1[k].0) / 1e9,
            100.0 * rate(int8_1[k].0) / peaks[1],
        );
    }
    println!(
        "\nthe host stole {} of the time the CPUs wanted during the engine's runs, {} during burn's (hypervisor steal)",
        steal_percent(engine_steal),
        steal_percent(burn_steal)
    );
    if std::env::var_os("COGTRAJ_BENCH_NO_SERVER").is_none() {
        end_to_end()?;
    }
    Ok(())
}

/// The server end to end at 10 and 100 frames/s (see the module docs), microseconds.
fn end_to_end() -> anyhow::Result<()> {
    let server = ServerCommand { program: env!("CARGO_BIN_EXE_cogtraj-perf").into(), prefix: Vec::new() };
    let recordings = TrafficSource::Synthetic.load()?;
    println!("\nserver end to end, cognitive/engine-int8, 100 agents, 64 targets, WaitSet, microseconds:\n");
    println!("| frames/s | server | measured | lost | host steal | path or stage | p50 | p90 | p99 | p99.9 |");
    println!("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |");
    // The server's default (its threads pinned to the last two CPUs, running ahead, rehearsing
    // each step before its frame), without rehearsing, without running ahead, and not pinned.
    let runs = [
        (10.0, "", true, true),
        (100.0, "", true, true),
        (10.0, "", true, false),
        (10.0, "", false, true),
        (100.0, "", false, true),
        (10.0, "-1", true, true),
        (100.0, "-1", true, true),
    ];
    for (rate_hz, cpus, run_ahead, rehearse) in runs {
        let config = LoadConfig {
            rate_hz,
            seconds: 10.0,
            subscribers: 0,
            cpus: cpus.into(),
            run_ahead,
            rehearse_us: (!rehearse).then_some(0),
            ..LoadConfig::default()
        };
        let r = run(&config, &recordings, &server, &|_| {})?;
        let planner = r.planner();
        // The work run ahead between frames, from the server's own report (warm-up included).
        let ahead = r.server.as_ref().and_then(|m| m.stage("ahead")).filter(|s| s.count > 0);
        let rows = std::iter::once(("planner (shared memory)".to_string(), &planner.latency))
            .chain(r.stages.iter().map(|s| (format!("stage {}", s.stage), s)))
            .chain(
                ahead.map(|s| (format!("server: run ahead between frames, {} times (warm-up included)", s.count), s)),
            );
        for (name, s) in rows {
            let threads = match (cpus.is_empty(), run_ahead, rehearse) {
                (true, true, true) => "pinned",
                (true, true, false) => "pinned, not rehearsed",
                (true, false, _) => "pinned, not ahead",
                (false, _, _) => "not pinned",
            };
            println!(
                "| {rate_hz} | {threads} | {} | {} | {} | {name} | {:.0} | {:.0} | {:.0} | {:.0} |",
                r.sent,
                planner.lost,
                steal_percent(r.host_steal),
                s.p50_us,
                s.p90_us,
                s.p99_us,
                s.p999_us
            );
        }
        if !r.valid {
            println!("(the harness missed its schedule: {})", r.invalid_reason.as_deref().unwrap_or("unknown"));
        }
    }
    Ok(())
}
