//! Benchmarks of cogtraj; run them with `cargo bench -p cogtraj-perf`.
//!
//! - `round_trip`: perception -> server -> planner over shared memory and over zenoh, ping-pong
//!   (one frame in flight), for both server wait modes; p50 / p99 / p99.9 / max in microseconds.
//! - `codec`, `windows`, `features`, `network`, `engine`: see each file's docs.
//!
//! The load-test harness, binary `cogtraj-perf`, is [`load`]: recorded or synthetic traffic at a
//! fixed schedule into a real server, sweeps, a capacity search and a report with plots.
//!
//! This library also holds what several benchmarks share: [`highway_windows`], [`highway_frames`],
//! [`server_cpus`].
#![deny(missing_docs)]

pub mod load;

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::data::windows::{FUTURE, State};
use cogtraj_models::features::online::OnlineFeatures;
use cogtraj_models::net::input::Sample;

/// The CPUs a server pins its frame loop and its helpers to by default, `(frame loop,
/// helpers)`: the last two this process may use (`None` with fewer). Benchmarks of the engine
/// on two threads pin as the server does, or an unpinned helper woken late would measure the
/// virtual machine's scheduler (docs/performance.md, "Idle servers").
pub fn server_cpus() -> Option<(usize, usize)> {
    match cogtraj_models::helper::allowed_cpus().as_slice() {
        [.., frame_loop, helpers] => Some((*frame_loop, *helpers)),
        _ => None,
    }
}

/// Every vehicle's window (as the network reads it, no future) after 20 steps at 5 Hz of a
/// synthetic 5-lane highway of `vehicles` vehicles on `road_length` metres, through the server's
/// own feature path (`OnlineFeatures`).
///
/// # Errors
/// When the feature engine refuses a state (it never should on the synthetic scene).
pub fn highway_windows(vehicles: u32, road_length: f32) -> anyhow::Result<Vec<Sample>> {
    let mut frames = highway_frames(vehicles, road_length, 1)?;
    Ok(frames.pop().unwrap_or_default())
}

/// [`highway_windows`] at each of `frames` consecutive 5 Hz steps after the 20th: what a
/// server's network reads at a stream's successive steps (so past steps' projections can be
/// reused from one to the next).
///
/// # Errors
/// As [`highway_windows`].
pub fn highway_frames(vehicles: u32, road_length: f32, frames: usize) -> anyhow::Result<Vec<Vec<Sample>>> {
    let mut scene = HighwayScene::new(HighwayConfig { vehicles, lanes: 5, road_length, ..HighwayConfig::default() });
    let mut online = OnlineFeatures::new();
    let mut out = Vec::with_capacity(frames);
    for step in 0..(19 + frames) as i64 {
        scene.step(0.2);
        let frame: Vec<(u32, State)> = scene.agents().map(|a| (a.id, State::from(a))).collect();
        online.observe(step, &frame)?;
        if step >= 19 {
            let ids: Vec<u32> = scene.agents().map(|a| a.id).collect();
            let windows = ids
                .iter()
                .map(|&id| Ok(Sample::new(&online.window(id)?, &online.history(id), &[None; FUTURE], 0)))
                .collect::<anyhow::Result<Vec<_>>>()?;
            out.push(windows);
        }
    }
    Ok(out)
}
