//! The burn network (f32, flex backend): forward latency for 1, 16, 64 and 128 targets, the
//! training step time, and the multiply-accumulate budget per target.
//!
//! Inputs come from the server's own feature path: a synthetic 5-lane highway of 128 vehicles
//! (about 16 m between vehicles of a lane, like dense SUMO traffic) stepped at 5 Hz through `OnlineFeatures` for 20 steps, then every vehicle's window as a
//! sample. Weights: the shipped `models/weights/cognitive` (or the directory in
//! `COGTRAJ_WEIGHTS`). Forward: batch building, the network and the conversion to the wire form,
//! median of 30 runs after 3 of warm-up. Training step: forward, backward and an Adam update on
//! a batch of 128, median of 10.

use std::path::PathBuf;
use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::Device;
use cogtraj_models::net::budget::Scene;
use cogtraj_models::net::input::{Batch, Sample};
use cogtraj_models::net::window::WindowInput;
use cogtraj_models::net::{NetworkConfig, to_predictions};
use cogtraj_models::train::loss::{Objective, TaskWeights, Terms};
use cogtraj_models::weights;
use cogtraj_perf::highway_windows;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> anyhow::Result<()> {
    let dir = std::env::var_os("COGTRAJ_WEIGHTS")
        .map_or_else(|| cogtraj_proto::package_dir!().join("../models/weights/cognitive"), PathBuf::from);
    let device = Device::flex();
    let (network, card) = weights::load(&dir, &device)?;
    let samples = highway_windows(128, 400.0)?;
    let ids: Vec<u32> = samples.iter().map(|s| s.vehicles[0]).collect();
    let mean_agents = samples.iter().map(|s| s.agents).sum::<usize>() as f64 / samples.len() as f64;
    println!("network {} ({}), f32 on the flex backend; {mean_agents:.1} agents per window", card.name, dir.display());
    println!("{:>8} {:>12} {:>14}", "targets", "forward ms", "us per target");
    for n in [1usize, 16, 64, 128] {
        let refs: Vec<&Sample> = samples[..n].iter().collect();
        let origins: Vec<[f32; 2]> = refs.iter().map(|s| s.position()).collect();
        let mut times = Vec::new();
        for k in 0..33 {
            let t = Instant::now();
            let out = network.forward(&Batch::new(&refs, &card.scale, &device));
            std::hint::black_box(to_predictions(&out, &origins, &ids[..n]));
            if k >= 3 {
                times.push(t.elapsed().as_secs_f64());
            }
        }
        let m = median(times);
        println!("{n:>8} {:>12.2} {:>14.1}", m * 1e3, m * 1e6 / n as f64);
    }

    // Training step: the future is made up (constant velocity) since only the time matters.
    let train_device = Device::flex().autodiff();
    let mut trainee = card.network.init(&train_device);
    let mut optimizer = AdamConfig::new().init();
    let weights = TaskWeights::new(&train_device);
    let batch_samples: Vec<Sample> = samples
        .iter()
        .map(|s| {
            let mut s = s.clone();
            let v = s.velocity();
            s.future = std::array::from_fn(|k| Some([v[0] * 0.2 * (k + 1) as f32, v[1] * 0.2 * (k + 1) as f32]));
            s
        })
        .collect();
    let refs: Vec<&Sample> = batch_samples.iter().collect();
    let mut times = Vec::new();
    for _ in 0..12 {
        let t = Instant::now();
        let batch = Batch::new(&refs, &card.scale, &train_device);
        let loss = Terms::new(&trainee.forward(&batch), &batch, false).loss(Objective::Kendall, &weights);
        let grads = GradientsParams::from_grads(loss.backward(), &trainee);
        trainee = optimizer.step(1e-4, trainee, grads);
        times.push(t.elapsed().as_secs_f64());
    }
    println!("training step, batch of 128: {:.0} ms (median of 12)", median(times) * 1e3);

    if let NetworkConfig::Cognitive(config) = &card.network {
        let scene = Scene { agents: 100, targets: 64, window_agents: mean_agents.round() as usize };
        println!(
            "multiply-accumulates per target, 64 targets of a 100-agent scene, {} agents per window:",
            scene.window_agents
        );
        let large = config.clone().with_d_model(64).with_d_priority(64).with_d_decoder(64);
        for (name, config) in [("shipped", config.clone()), ("large (64/64/64)", large)] {
            let (serving, direct) = (config.budget(scene, true), config.budget(scene, false));
            println!(
                "  {name}: serving-aware {:.2} M (shared per-agent {:.2} M, pairs {:.2} M, decoder {:.2} M); direct {:.2} M",
                serving.total() / 1e6,
                serving.shared / 1e6,
                serving.pairs / 1e6,
                serving.decoder / 1e6,
                direct.total() / 1e6
            );
        }
    }
    Ok(())
}
