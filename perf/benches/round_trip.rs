//! Round-trip latency through the server: perception sends a frame of 40 agents, the bench waits
//! for its prediction set on shared memory and then on zenoh before sending the next (ping-pong,
//! one frame in flight). Latency is measured from the frame's timestamp to the set's arrival.
//! A zenoh set that does not come within a second (zenoh drops sets under congestion rather than
//! stall the server) is counted as lost, with the sets the server itself dropped for zenoh.
//!
//! The server runs in-process on its own thread, exactly as `serve` runs it; the machine has two
//! cores, so server and bench each get one (not pinned). Bounded: at most `FRAMES` frames or
//! `BUDGET` per wait mode.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use cogtraj_client::{
    HighwayConfig, HighwayScene, PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints,
};
use cogtraj_proto::now_ns;
use cogtraj_server::Server;
use cogtraj_server::config::{ModelChoice, RawConfig, RawZenoh, WaitMode};
use cogtraj_server::metrics::{latency_histogram, record_ns, summarize};

const WARMUP: u64 = 200;
const FRAMES: u64 = 3_000;
const BUDGET: Duration = Duration::from_secs(30);

fn main() -> anyhow::Result<()> {
    println!("round trip perception -> server -> subscriber, 40 agents per frame, microseconds");
    println!(
        "{:<10} {:<14} {:>7} {:>5} {:>9} {:>9} {:>9} {:>9}",
        "wait", "path", "count", "lost", "p50", "p99", "p99.9", "max"
    );
    for wait in [WaitMode::Waitset, WaitMode::BusyPoll] {
        bench(wait, false)?;
        bench(wait, true)?;
    }
    Ok(())
}

/// One configuration; `with_zenoh` false runs the server with shared memory only, so the two
/// transports can be told apart.
fn bench(wait: WaitMode, with_zenoh: bool) -> anyhow::Result<()> {
    let namespace = format!("bench-{}-{wait:?}", std::process::id()).to_lowercase();
    let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let config = RawConfig {
        namespace: Some(namespace.clone()),
        wait: Some(wait),
        // The transports are measured: the cheapest predictor, so the model does not hide them.
        model: Some(ModelChoice::ConstantVelocity),
        log_interval_s: Some(0.0),
        zenoh: Some(RawZenoh {
            enabled: Some(with_zenoh),
            listen: Some(vec![endpoint.clone()]),
            ..RawZenoh::default()
        }),
        ..RawConfig::default()
    }
    .validate()?;

    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let server_stop = Arc::clone(&stop);
    let server = std::thread::spawn(move || -> anyhow::Result<cogtraj_proto::metrics::MetricsReport> {
        let mut server = Server::new(config)?;
        let _ = ready_tx.send(());
        server.run(&server_stop)?;
        Ok(server.metrics())
    });
    ready_rx.recv_timeout(Duration::from_secs(30)).context("server did not start")?;

    let planner = PlannerSubscriber::new(&namespace)?;
    let remote = if with_zenoh {
        let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint))?;
        remote.wait_for_server(Duration::from_secs(10))?;
        Some(remote)
    } else {
        None
    };
    let mut perception = PerceptionPublisher::new(&namespace, 0)?;
    let mut scene = HighwayScene::new(HighwayConfig::default());

    let (mut shm, mut zenoh) = (latency_histogram(), latency_histogram());
    let start = Instant::now();
    let mut zenoh_lost = 0u64;
    for k in 0..WARMUP + FRAMES {
        if start.elapsed() > BUDGET {
            break;
        }
        scene.step(0.1);
        let mut frame = perception.loan()?;
        for agent in scene.agents() {
            frame.push(*agent)?;
        }
        let sequence = frame.send()?;
        let set = planner.receive_timeout(Duration::from_secs(1))?.context("no answer on shared memory")?;
        let shm_ns = now_ns().saturating_sub(set.header().frame_timestamp_ns);
        anyhow::ensure!(set.header().sequence == sequence, "shared memory answered another frame");
        drop(set);
        if k >= WARMUP {
            record_ns(&mut shm, shm_ns);
        }
        if let Some(remote) = &remote {
            // This frame's set, within a second: zenoh's congestion control drops a set rather
            // than block the server (CongestionControl::Drop), which a busy host can cause; such
            // a set is counted as lost, and a late set of an earlier frame is passed over.
            let deadline = Instant::now() + Duration::from_secs(1);
            let mut answered = false;
            while let Some(set) = remote.recv_timeout(deadline.saturating_duration_since(Instant::now()))? {
                if set.header.sequence == sequence {
                    if k >= WARMUP {
                        record_ns(&mut zenoh, now_ns().saturating_sub(set.header.frame_timestamp_ns));
                    }
                    answered = true;
                    break;
                }
            }
            zenoh_lost += u64::from(!answered && k >= WARMUP);
        }
    }
    // Relaxed: the flag only asks the server loop to return.
    stop.store(true, Ordering::Relaxed);
    let report = server.join().map_err(|_| anyhow::anyhow!("server thread panicked"))??;

    let paths: &[(&str, &_, u64)] = if with_zenoh {
        &[("shared memory", &shm, 0), ("zenoh", &zenoh, zenoh_lost)]
    } else {
        &[("shm only", &shm, 0)]
    };
    for (path, histogram, lost) in paths {
        let s = summarize(path, histogram);
        println!(
            "{:<10} {:<14} {:>7} {:>5} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            format!("{wait:?}").to_lowercase(),
            s.stage,
            s.count,
            lost,
            s.p50_us,
            s.p99_us,
            s.p999_us,
            s.max_us
        );
    }
    let stage_p50s: Vec<String> = report.stages.iter().map(|s| format!("{} {:.1}", s.stage, s.p50_us)).collect();
    println!(
        "{:<10} server stage p50s: {}; sets dropped for zenoh by the server (behind): {}",
        "",
        stage_p50s.join(", "),
        report.counters.publish_failures
    );
    Ok(())
}
