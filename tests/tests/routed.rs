//! A routed deployment: the server and a remote subscriber each connect, in zenoh client mode,
//! to a router (a zenoh session in router mode, which is what `zenohd` runs) and to nothing
//! else; sets and metrics queries pass through the router. The same run measures a direct peer
//! connection for comparison (printed with `--nocapture`).

mod support;

use std::process::Command;
use std::time::{Duration, Instant};

use cogtraj_client::{HighwayConfig, HighwayScene, PerceptionPublisher, RemoteSubscriber, ZenohEndpoints, ZenohMode};
use cogtraj_proto::now_ns;
use support::{ChildGuard, free_port, services_of, unique_namespace};

const FRAMES: u64 = 40;

fn start(namespace: &str, zenoh: &[&str]) -> ChildGuard {
    let mut command = Command::new(env!("CARGO_BIN_EXE_server-under-test"));
    command.args(["serve", "--namespace", namespace, "--log-interval-s", "0", "--model", "constant-velocity"]);
    command.args(zenoh);
    let server = ChildGuard::spawn("server", command).unwrap();
    server.wait_for_line(Duration::from_secs(30), |l| l.starts_with("ready")).expect("the server is ready");
    server
}

/// Sends `FRAMES` frames at 50 frames/s; returns the latency of each set the subscriber got, ns.
fn measure(namespace: &str, remote: &RemoteSubscriber) -> Vec<u64> {
    remote.wait_for_server(Duration::from_secs(10)).expect("the metrics query reaches the server");
    std::thread::sleep(Duration::from_millis(300));
    let mut perception = PerceptionPublisher::new(namespace, 0).unwrap();
    let mut scene = HighwayScene::new(HighwayConfig { vehicles: 20, ..HighwayConfig::default() });
    let mut latencies = Vec::new();
    for _ in 0..FRAMES {
        scene.step(0.02);
        let mut frame = perception.loan().unwrap();
        for a in scene.agents() {
            frame.push(*a).unwrap();
        }
        frame.send().unwrap();
        let deadline = Instant::now() + Duration::from_millis(20);
        while let Some(set) = remote.recv_timeout(deadline.saturating_duration_since(Instant::now())).unwrap() {
            latencies.push(now_ns() - set.header.frame_timestamp_ns);
        }
    }
    while let Some(set) = remote.recv_timeout(Duration::from_millis(500)).unwrap() {
        latencies.push(now_ns() - set.header.frame_timestamp_ns);
    }
    latencies
}

fn median_us(mut v: Vec<u64>) -> f64 {
    v.sort_unstable();
    v[v.len() / 2] as f64 / 1e3
}

#[test]
fn sets_and_metrics_pass_through_a_router_between_clients() {
    let router_at = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let _router = ZenohEndpoints::listen_on(&router_at).in_mode(ZenohMode::Router).open().unwrap();

    let routed = unique_namespace("routed");
    let mut server =
        start(&routed, &["--zenoh-listen", "none", "--zenoh-connect", &router_at, "--zenoh-mode", "client"]);
    let remote =
        RemoteSubscriber::new(&routed, &ZenohEndpoints::connect_to(&router_at).in_mode(ZenohMode::Client)).unwrap();
    let through_router = measure(&routed, &remote);
    drop(remote);
    assert!(server.stop().is_some_and(|s| s.success()));
    assert_eq!(through_router.len() as u64, FRAMES, "every set crossed the router");

    let direct = unique_namespace("direct");
    let at = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let mut server = start(&direct, &["--zenoh-listen", &at]);
    let remote = RemoteSubscriber::new(&direct, &ZenohEndpoints::connect_to(&at)).unwrap();
    let peer = measure(&direct, &remote);
    drop(remote);
    assert!(server.stop().is_some_and(|s| s.success()));
    assert_eq!(peer.len() as u64, FRAMES);

    println!(
        "zenoh latency, median of {FRAMES} sets of 20 targets: through a router {:.0} us, direct peer {:.0} us",
        median_us(through_router),
        median_us(peer)
    );
    assert!(services_of(&routed).is_empty() && services_of(&direct).is_empty(), "services left behind");
}
