//! A routed deployment across hosts: the server and a remote subscriber each in a network
//! namespace of their own (made by the test with `ip netns` and veth pairs, addresses of its
//! own), joined only through a zenoh router in the test process; neither namespace has a route to
//! the other. The sets cross the router. The same run then joins the two namespaces with a
//! direct link and measures the peer connection, for comparison (printed with `--nocapture`).
//! On both routes every set arrives or is counted lost by the subscriber, but for the first few,
//! which zenoh drops unseen while the subscriber's declaration travels
//! (`Received::assert_complete`).
//!
//! The router is a zenoh session in router mode (`ZenohMode::Router`), the same code `zenohd`
//! runs, so the test needs no second build of zenoh. Making namespaces needs root (CAP_NET_ADMIN)
//! and iproute2: without them the test says so and passes without running.

mod support;

use std::process::Command;
use std::time::{Duration, Instant};

use cogtraj_client::{PerceptionPublisher, ZenohEndpoints, ZenohMode};
use cogtraj_proto::{AgentKind, AgentState};
use support::ChildGuard;

const FRAMES: u64 = 40;

/// Runs `ip <args>`; panics with its stderr when it fails.
fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("ip (iproute2)");
    assert!(out.status.success(), "ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr));
}

/// Network namespaces and links of this test, deleted when dropped (also when the test fails).
struct Hosts {
    namespaces: Vec<String>,
    links: Vec<String>,
}

impl Hosts {
    /// A namespace `name` joined to the root namespace by a veth pair: `host/24` inside, `root/24`
    /// outside.
    fn add(&mut self, name: &str, link: &str, root: &str, host: &str) {
        ip(&["netns", "add", name]);
        self.namespaces.push(name.to_owned());
        let inner = format!("{link}p");
        ip(&["link", "add", link, "type", "veth", "peer", "name", &inner]);
        self.links.push(link.to_owned());
        ip(&["link", "set", &inner, "netns", name]);
        ip(&["addr", "add", &format!("{root}/24"), "dev", link]);
        ip(&["link", "set", link, "up"]);
        ip(&["netns", "exec", name, "ip", "addr", "add", &format!("{host}/24"), "dev", &inner]);
        ip(&["netns", "exec", name, "ip", "link", "set", &inner, "up"]);
        ip(&["netns", "exec", name, "ip", "link", "set", "lo", "up"]);
    }

    /// A direct veth link between two namespaces: `a_addr/24` in `a`, `b_addr/24` in `b`.
    fn join(&mut self, a: &str, b: &str, link: &str, a_addr: &str, b_addr: &str) {
        let inner = format!("{link}p");
        ip(&["link", "add", link, "type", "veth", "peer", "name", &inner]);
        self.links.push(link.to_owned());
        ip(&["link", "set", link, "netns", a]);
        ip(&["link", "set", &inner, "netns", b]);
        ip(&["netns", "exec", a, "ip", "addr", "add", &format!("{a_addr}/24"), "dev", link]);
        ip(&["netns", "exec", a, "ip", "link", "set", link, "up"]);
        ip(&["netns", "exec", b, "ip", "addr", "add", &format!("{b_addr}/24"), "dev", &inner]);
        ip(&["netns", "exec", b, "ip", "link", "set", &inner, "up"]);
    }

    /// Whether `to` is reachable from namespace `from` by its routes.
    fn routable(from: &str, to: &str) -> bool {
        Command::new("ip")
            .args(["netns", "exec", from, "ip", "route", "get", to])
            .output()
            .is_ok_and(|o| o.status.success())
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        for link in &self.links {
            let _ = Command::new("ip").args(["link", "del", link]).output();
        }
        for name in &self.namespaces {
            let _ = Command::new("ip").args(["netns", "del", name]).output();
        }
    }
}

fn can_make_namespaces() -> bool {
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    root && Command::new("ip").arg("-V").output().is_ok_and(|o| o.status.success())
}

/// `program args` inside network namespace `netns`, as a guarded child.
fn in_netns(netns: &str, name: &str, program: &str, args: &[&str]) -> ChildGuard {
    let mut command = Command::new("ip");
    command.args(["netns", "exec", netns, program]).args(args);
    ChildGuard::spawn(name, command).unwrap()
}

/// What a listener saw of a run.
struct Received {
    /// Each set's sequence number and latency, ns, in the order they came.
    sets: Vec<(u64, u64)>,
    /// Sets the listener counted as lost between two it received (zenoh drops rather than stall).
    missed: u64,
}

impl Received {
    /// Checks that every set came or was counted lost: the sets received, the gaps the listener
    /// counted, and the sets sent before the first one that arrived add up to `FRAMES`. Sets put
    /// before the subscriber's declaration reached the publisher's side are the only ones nobody
    /// can count (zenoh drops them), so only the first few may be missing that way.
    fn assert_complete(&self, route: &str) {
        let first = self.sets.first().map(|s| s.0).expect("sets arrive");
        assert!(first < 5, "{route}: the first set to arrive was the {first}th");
        assert_eq!(self.sets.len() as u64 + self.missed + first, FRAMES, "{route}: every set came or was counted");
        if self.sets.len() as u64 != FRAMES {
            println!(
                "{route}: {} of {FRAMES} sets, {} counted missed, {first} before the first",
                self.sets.len(),
                self.missed
            );
        }
    }

    fn median_us(&self) -> f64 {
        let mut v: Vec<u64> = self.sets.iter().map(|s| s.1).collect();
        v.sort_unstable();
        v[v.len() / 2] as f64 / 1e3
    }
}

/// Starts the server in `netns` with `zenoh` flags, a listener in `listener_netns` connecting to
/// `connect` in `mode`, sends `FRAMES` frames at 50 frames/s; returns what the listener saw.
fn run(namespace: &str, netns: &str, zenoh: &[&str], listener_netns: &str, connect: &str, mode: &str) -> Received {
    let mut args = vec!["serve", "--namespace", namespace, "--log-interval-s", "0", "--model", "constant-velocity"];
    args.extend_from_slice(zenoh);
    let mut server = in_netns(netns, "server", env!("CARGO_BIN_EXE_server-under-test"), &args);
    server.wait_for_line(Duration::from_secs(30), |l| l.starts_with("ready")).expect("the server is ready");
    let listener_args = [
        "listener",
        "--namespace",
        namespace,
        "--connect",
        connect,
        "--mode",
        mode,
        "--print-latency",
        "--idle-exit-ms",
        "1000",
    ];
    let listener = in_netns(listener_netns, "listener", env!("CARGO_BIN_EXE_testbed"), &listener_args);
    listener.wait_for_line(Duration::from_secs(30), |l| l == "ready").expect("the listener reaches the server");
    std::thread::sleep(Duration::from_millis(200));
    let mut perception = PerceptionPublisher::new(namespace, 0).unwrap();
    for k in 0..FRAMES {
        let mut frame = perception.loan().unwrap();
        for id in 0..20 {
            let agent = AgentState::new(id, AgentKind::Human).with_position(10.0 * id as f32 + 0.4 * k as f32, 0.0);
            frame.push(agent.with_velocity(20.0, 0.0)).unwrap();
        }
        frame.send().unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut received = Received { sets: Vec::new(), missed: 0 };
    let deadline = Instant::now() + Duration::from_secs(30);
    while let Some(line) = listener.next_line(deadline.saturating_duration_since(Instant::now())) {
        if let Some(rest) = line.strip_prefix("missed ") {
            received.missed = rest.parse().expect("missed <count>");
            break;
        }
        if let Some(rest) = line.strip_prefix("latency ") {
            let mut fields = rest.split(' ').map(|v| v.parse().expect("latency <seq> <ns>"));
            received.sets.push((fields.next().expect("a sequence"), fields.next().expect("a latency")));
        }
    }
    assert!(server.stop().is_some_and(|s| s.success()), "the server stops cleanly");
    received
}

#[test]
fn a_server_and_a_subscriber_on_separate_hosts_meet_only_through_a_router() {
    if !can_make_namespaces() {
        eprintln!("skipped: making network namespaces needs root and iproute2");
        return;
    }
    let tag = std::process::id() % 100_000;
    let net = 100 + tag % 100;
    let (server_ns, subscriber_ns) = (format!("ct{tag}s"), format!("ct{tag}c"));
    let address = |subnet: u32, host: u32| format!("10.{net}.{subnet}.{host}");
    let mut hosts = Hosts { namespaces: Vec::new(), links: Vec::new() };
    hosts.add(&server_ns, &format!("ct{tag}vs"), &address(1, 1), &address(1, 2));
    hosts.add(&subscriber_ns, &format!("ct{tag}vc"), &address(2, 1), &address(2, 2));
    assert!(!Hosts::routable(&subscriber_ns, &address(1, 2)), "the subscriber's host has no route to the server's");
    assert!(!Hosts::routable(&server_ns, &address(2, 2)), "nor the server's to the subscriber's");

    let port = support::free_port().unwrap();
    let router = ZenohEndpoints {
        listen: vec![format!("tcp/{}:{port}", address(1, 1)), format!("tcp/{}:{port}", address(2, 1))],
        ..ZenohEndpoints::default()
    }
    .in_mode(ZenohMode::Router)
    .open()
    .unwrap();
    let routed = support::unique_namespace("netns-routed");
    let to_router = format!("tcp/{}:{port}", address(1, 1));
    let server_flags = ["--zenoh-listen", "none", "--zenoh-connect", &to_router, "--zenoh-mode", "client"];
    let through_router =
        run(&routed, &server_ns, &server_flags, &subscriber_ns, &format!("tcp/{}:{port}", address(2, 1)), "client");
    through_router.assert_complete("through the router");
    drop(router);

    // The same two hosts joined directly: the server listens on the link, the subscriber is a peer.
    hosts.join(&server_ns, &subscriber_ns, &format!("ct{tag}vd"), &address(3, 1), &address(3, 2));
    let direct = support::unique_namespace("netns-direct");
    let on_link = format!("tcp/{}:{port}", address(3, 1));
    let peer = run(&direct, &server_ns, &["--zenoh-listen", &on_link], &subscriber_ns, &on_link, "peer");
    peer.assert_complete("direct peer");
    println!(
        "zenoh across network namespaces, median of {FRAMES} sets of 20 targets: through a router {:.0} us, \
         direct peer {:.0} us",
        through_router.median_us(),
        peer.median_us()
    );
    assert!(support::services_of(&routed).is_empty() && support::services_of(&direct).is_empty());
}
