//! The engine bench's batches for other runtimes, and cogtraj's own times on them: the half of
//! `perf/replica/run` that is Rust (the other half, `perf/replica/compare.py`, runs the same
//! network in PyTorch and ONNX Runtime on these batches).
//!
//! `cargo run --release -p cogtraj-perf --example runtime_batches -- --out DIR`
//!
//! For 64 targets of the 100-vehicle highway and 128 of the 256-vehicle one (the scenes and
//! first 5 Hz step of `cargo bench --bench engine`), writes `DIR/batch-<targets>.safetensors`:
//! burn's padded input tensors ([`Batch`]: `safety [B, A, 80]`, `behaviour [B * A, 16, 18]`,
//! `priority [B * A, 16, 12]`, `adjacency [B, A, A]`, `padding [B, A]` as 0/1, `velocity
//! [B, 2]` in m/s) and burn's outputs on them (`mu`, `sigma [B, 9, 25, 2]` in metres, `rho
//! [B, 9, 25]`, `log_p [B, 9]`). Then times, as medians of 25 passes after 3 of warm-up,
//! burn-f32 (batch building and forward, its own thread pool) and engine-f32 and engine-int8
//! (packing and forward) on one and two threads, pinned as the server pins them, and writes the
//! medians to `DIR/cogtraj.json` (milliseconds), and prints the share of the time the CPUs
//! wanted that the host stole meanwhile. Weights: `models/weights/cognitive` or `--weights`.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use burn::tensor::{Device, Tensor};
use clap::Parser;
use cogtraj_models::engine::{Engine, Precision};
use cogtraj_models::net::input::{Batch, Sample};
use cogtraj_models::weights;
use cogtraj_perf::load::{HostTicks, steal_percent};
use cogtraj_perf::{highway_frames, server_cpus};
use cogtraj_proto::TargetPrediction;
use safetensors::tensor::{Dtype, TensorView};

/// Passes timed per runtime and batch (after 3 of warm-up).
const RUNS: usize = 25;

/// Writes the bench's batches for other runtimes and times cogtraj on them.
#[derive(Parser)]
struct Args {
    /// Directory for the batches and `cogtraj.json` (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Model directory (`model.json`, `model.safetensors`).
    #[arg(long, default_value_os_t = cogtraj_proto::package_dir!().join("../models/weights/cognitive"))]
    weights: PathBuf,
}

/// Median seconds of [`RUNS`] passes of `f` after 3 of warm-up.
fn median_seconds(mut f: impl FnMut()) -> f64 {
    let mut times: Vec<f64> = (0..RUNS + 3)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64()
        })
        .skip(3)
        .collect();
    times.sort_by(f64::total_cmp);
    times[RUNS / 2]
}

/// A tensor's values, its shape and their little-endian bytes, for safetensors.
fn entry<const D: usize>(t: Tensor<D>) -> anyhow::Result<(Vec<usize>, Vec<u8>)> {
    let shape = t.dims().to_vec();
    let values: Vec<f32> = t.into_data().try_to_vec().map_err(|e| anyhow::anyhow!("{e:?}"))?;
    Ok((shape, values.iter().flat_map(|v| v.to_le_bytes()).collect()))
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out).with_context(|| format!("creating {}", args.out.display()))?;
    let device = Device::flex();
    let cpus = server_cpus();
    cogtraj_models::helper::pin_helpers_to(cpus.map(|(_, helpers)| helpers));
    let (network, card) = weights::load(&args.weights, &device)?;
    let engines = [
        ("engine-f32, 1 thread", Precision::F32, 1),
        ("engine-f32, 2 threads", Precision::F32, 2),
        ("engine-int8, 1 thread", Precision::Int8, 1),
        ("engine-int8, 2 threads", Precision::Int8, 2),
    ];
    let mut engines: Vec<(&str, Engine)> = engines
        .into_iter()
        .map(|(name, precision, threads)| Ok((name, Engine::load(&args.weights, precision)?.with_threads(threads))))
        .collect::<anyhow::Result<_>>()?;
    let (small, large) = (highway_frames(100, 320.0, 1)?, highway_frames(256, 820.0, 1)?);
    let mut timings: BTreeMap<String, BTreeMap<String, f64>> = BTreeMap::new();
    let host_before = HostTicks::now();
    for (targets, scene) in [(64usize, &small[0]), (128, &large[0])] {
        let chunk: Vec<&Sample> = scene[..targets].iter().collect();
        let ids: Vec<u32> = chunk.iter().map(|s| s.vehicles[0]).collect();
        let batch = Batch::new(&chunk, &card.scale, &device);
        let output = network.forward(&batch);
        let padding = batch.padding.clone().float();
        let tensors = [
            ("safety", entry(batch.safety.clone())?),
            ("behaviour", entry(batch.behaviour.clone())?),
            ("priority", entry(batch.priority.clone())?),
            ("adjacency", entry(batch.adjacency.clone())?),
            ("padding", entry(padding)?),
            ("velocity", entry(batch.velocity.clone())?),
            ("mu", entry(output.mu.clone())?),
            ("sigma", entry(output.sigma.clone())?),
            ("rho", entry(output.rho.clone())?),
            ("log_p", entry(output.mode_log_probabilities())?),
        ];
        let views = tensors
            .iter()
            .map(|(name, (shape, bytes))| Ok((*name, TensorView::new(Dtype::F32, shape.clone(), bytes)?)))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let path = args.out.join(format!("batch-{targets}.safetensors"));
        safetensors::serialize_to_file(views, None, &path).with_context(|| format!("writing {}", path.display()))?;
        let mut times = BTreeMap::new();
        let burn = median_seconds(|| {
            std::hint::black_box(network.forward(&Batch::new(&chunk, &card.scale, &device)));
        });
        times.insert("burn-f32".to_string(), burn * 1e3);
        // The engines on a thread pinned as the server pins its frame loop (burn on the
        // unpinned main thread, with its own pool, as in the engine bench).
        let engine_times = std::thread::scope(|scope| {
            let runs = scope.spawn(|| {
                if let Some((frame_loop, _)) = cpus {
                    cogtraj_models::helper::pin_current_thread(frame_loop)?;
                }
                let mut out = vec![TargetPrediction::default(); targets];
                let times = engines
                    .iter_mut()
                    .map(|(name, engine)| {
                        (name.to_string(), median_seconds(|| engine.forward(&chunk, &ids, &mut out)) * 1e3)
                    })
                    .collect::<Vec<_>>();
                anyhow::Ok(times)
            });
            runs.join().map_err(|_| anyhow::anyhow!("the engine's runs panicked"))?
        })?;
        times.extend(engine_times);
        let agents = chunk.iter().map(|s| s.agents).sum::<usize>() as f64 / targets as f64;
        println!("{targets} targets ({agents:.1} agents per window) -> {}", path.display());
        for (name, ms) in &times {
            println!("  {name}: {ms:.3} ms");
        }
        timings.insert(targets.to_string(), times);
    }
    let steal = HostTicks::steal_since(host_before);
    println!("the host stole {} of the time the CPUs wanted meanwhile (hypervisor steal)", steal_percent(steal));
    let path = args.out.join("cogtraj.json");
    std::fs::write(&path, serde_json::to_string_pretty(&timings)?)
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
