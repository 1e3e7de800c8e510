//! Faults of the neighbours, each with what the server and the clients must do:
//! - a perception process killed and restarted, ten times (more than the eight publishers a
//!   namespace allows): every restart gets its publisher and is answered;
//! - a planner stopped for 10 s: the other planner gets every set, the stopped one resumes with
//!   the freshest sets its buffer holds, and counts what it missed;
//! - the server killed and restarted: the running perception, planner and zenoh subscriber go on
//!   by themselves; a zenoh subscriber killed and started again receives again;
//! - perception silent: its stream and agents are forgotten on time;
//! - SIGTERM under load: the frames the server received are answered, and no service is left
//!   once every process is gone.

mod support;

use std::process::Command;
use std::time::{Duration, Instant};

use cogtraj_client::{PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::{AgentKind, AgentState};
use support::{ChildGuard, services_of, start_server, start_testbed, unique_namespace};

fn endpoint() -> String {
    format!("tcp/127.0.0.1:{}", support::free_port().unwrap())
}

fn kill(child: &ChildGuard, signal: libc::c_int) {
    assert!(child.signal(signal), "the child is running");
}

/// The sequence of a `set <seq> <ids>` line.
fn set_sequence(line: &str) -> Option<u64> {
    line.strip_prefix("set ")?.split(' ').next()?.parse().ok()
}

/// Lines of `child` until its `done` (or `timeout`), with the time each arrived.
fn lines_until_done(child: &ChildGuard, timeout: Duration) -> Vec<(Instant, String)> {
    let deadline = Instant::now() + timeout;
    let mut lines = Vec::new();
    while let Some(line) = child.next_line(deadline.saturating_duration_since(Instant::now())) {
        if line == "done" {
            break;
        }
        lines.push((Instant::now(), line));
    }
    lines
}

#[test]
fn perception_killed_and_restarted_ten_times_is_answered_each_time() {
    let namespace = unique_namespace("perception-crash");
    let _server = start_server(&namespace, &endpoint(), &["--model", "constant-velocity"]).unwrap();
    let planner = PlannerSubscriber::new(&namespace).unwrap();
    for restart in 0..10 {
        let mut perception =
            start_testbed("perception", &["--namespace", &namespace, "--frames", "100000", "--period-ms", "5"], false)
                .unwrap();
        perception.wait_for_line(Duration::from_secs(30), |l| l.starts_with("frame ")).expect("it sends");
        let set = planner.receive_timeout(Duration::from_secs(10)).unwrap();
        assert!(set.is_some(), "restart {restart} is answered");
        kill(&perception, libc::SIGKILL);
        assert!(perception.wait_timeout(Duration::from_secs(5)).is_some());
        while planner.receive().unwrap().is_some() {}
    }
}

#[test]
fn a_planner_stopped_for_ten_seconds_resumes_with_the_freshest_and_the_other_misses_nothing() {
    let namespace = unique_namespace("planner-stop");
    let _server = start_server(&namespace, &endpoint(), &["--model", "constant-velocity"]).unwrap();
    let planner_args = ["--namespace", namespace.as_str(), "--idle-exit-ms", "2000"];
    let steady = start_testbed("planner", &planner_args, true).unwrap();
    let stopped = start_testbed("planner", &planner_args, true).unwrap();
    // 13 s of frames at 20 frames/s.
    let perception =
        start_testbed("perception", &["--namespace", &namespace, "--frames", "260", "--period-ms", "50"], false)
            .unwrap();
    perception.wait_for_line(Duration::from_secs(30), |l| l.starts_with("frame 20 ")).expect("it sends");
    kill(&stopped, libc::SIGSTOP);
    let mut sent_at_resume = 0;
    let resume = Instant::now() + Duration::from_secs(10);
    while let Some(line) = perception.next_line(resume.saturating_duration_since(Instant::now())) {
        if let Some(seq) = line.strip_prefix("frame ").and_then(|r| r.split(' ').next()).and_then(|s| s.parse().ok()) {
            sent_at_resume = seq;
        }
        if Instant::now() >= resume {
            break;
        }
    }
    kill(&stopped, libc::SIGCONT);
    let steady_sets: Vec<u64> =
        lines_until_done(&steady, Duration::from_secs(30)).iter().filter_map(|(_, l)| set_sequence(l)).collect();
    let stopped_sets: Vec<u64> =
        lines_until_done(&stopped, Duration::from_secs(30)).iter().filter_map(|(_, l)| set_sequence(l)).collect();
    assert_eq!(steady_sets, (0..260).collect::<Vec<_>>(), "the running planner got every set");
    let jump = stopped_sets.windows(2).position(|w| w[1] != w[0] + 1).expect("the stopped planner missed sets");
    let (before, after) = (stopped_sets[jump], stopped_sets[jump + 1]);
    let buffer = cogtraj_client::services::ServiceLimits::default().planner_buffer as u64;
    assert!(
        after + buffer + 2 >= sent_at_resume,
        "resumed at set {after}, {sent_at_resume} sent by then: no older than its {buffer}-set buffer"
    );
    assert!(stopped_sets[jump + 1..].windows(2).all(|w| w[1] == w[0] + 1), "and every set after it");
    assert!(after - before > 150, "10 s at 20 frames/s were missed ({before} to {after})");
}

#[test]
fn clients_go_on_by_themselves_when_the_server_is_killed_and_restarted() {
    let namespace = unique_namespace("server-crash");
    let at = endpoint();
    let mut server = start_server(&namespace, &at, &["--model", "constant-velocity"]).unwrap();
    let planner = start_testbed("planner", &["--namespace", &namespace, "--idle-exit-ms", "3000"], true).unwrap();
    let listener_args = ["--namespace", namespace.as_str(), "--connect", at.as_str(), "--idle-exit-ms", "3000"];
    let listener = start_testbed("listener", &listener_args, true).unwrap();
    let perception =
        start_testbed("perception", &["--namespace", &namespace, "--frames", "250", "--period-ms", "20"], false)
            .unwrap();
    perception.wait_for_line(Duration::from_secs(30), |l| l.starts_with("frame 50 ")).expect("it sends");
    kill(&server, libc::SIGKILL);
    assert!(server.wait_timeout(Duration::from_secs(5)).is_some());
    let restarted = Instant::now();
    let _server = start_server(&namespace, &at, &["--model", "constant-velocity"]).unwrap();
    println!("restarted and ready in {:.2} s", restarted.elapsed().as_secs_f64());
    // The zenoh subscriber killed and started again also receives again.
    perception.wait_for_line(Duration::from_secs(30), |l| l.starts_with("frame 150 ")).expect("it goes on");
    kill(&listener, libc::SIGKILL);
    let second_listener = start_testbed("listener", &listener_args, true).unwrap();

    let planner_sets: Vec<u64> =
        lines_until_done(&planner, Duration::from_secs(30)).iter().filter_map(|(_, l)| set_sequence(l)).collect();
    let second: Vec<u64> = lines_until_done(&second_listener, Duration::from_secs(30))
        .iter()
        .filter_map(|(_, l)| set_sequence(l))
        .collect();
    assert!(planner_sets.iter().any(|&s| s < 50), "answered before the kill");
    assert!(planner_sets.contains(&249), "the planner got sets after the restart, to the last: {planner_sets:?}");
    assert!(second.contains(&249), "the new zenoh subscriber receives: {second:?}");
    let lost = 250 - planner_sets.len();
    println!("sets the planner never got across the kill and restart: {lost} of 250");
}

#[test]
fn a_silent_stream_and_its_agents_are_forgotten_on_time() {
    let namespace = unique_namespace("silent");
    let at = endpoint();
    let _server = start_server(&namespace, &at, &["--model", "constant-velocity", "--evict-after-ms", "300"]).unwrap();
    let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&at)).unwrap();
    remote.wait_for_server(Duration::from_secs(20)).unwrap();
    let planner = PlannerSubscriber::new(&namespace).unwrap();
    let mut perception = PerceptionPublisher::new(&namespace, 0).unwrap();
    // Five agents for 10 frames of 50 ms, then agent 4 leaves while the frames go on.
    let mut last_sent = Instant::now();
    for k in 0..30u32 {
        let mut frame = perception.loan().unwrap();
        frame.timestamp_ns = cogtraj_proto::now_ns();
        for id in (0..5).filter(|&id| id != 4 || k < 10) {
            let agent = AgentState::new(id, AgentKind::Human).with_position(10.0 * id as f32 + k as f32, 0.0);
            frame.push(agent.with_velocity(20.0, 0.0)).unwrap();
        }
        frame.send().unwrap();
        last_sent = Instant::now();
        planner.receive_timeout(Duration::from_secs(5)).unwrap().expect("answered");
        std::thread::sleep(Duration::from_millis(50));
    }
    let report = remote.metrics(Duration::from_secs(5)).unwrap();
    assert_eq!(report.counters.agents_evicted, 1, "agent 4, unseen for 1 s of frame time");
    assert_eq!((report.streams, report.agents), (1, 4));
    // Then silence: the stream goes 300 ms of wall time after its last frame, which the server
    // received after `last_sent`.
    while remote.metrics(Duration::from_secs(5)).unwrap().streams == 1 {
        assert!(last_sent.elapsed() < Duration::from_secs(5), "the silent stream is dropped");
        std::thread::sleep(Duration::from_millis(20));
    }
    let gone = last_sent.elapsed();
    println!("silent stream dropped {:.0} ms after its last frame", gone.as_secs_f64() * 1e3);
    assert!(gone >= Duration::from_millis(300), "not before its time: {gone:?}");
    assert_eq!(remote.metrics(Duration::from_secs(5)).unwrap().agents, 0);
}

#[test]
fn sigterm_under_load_answers_what_was_received_and_leaves_no_service() {
    let namespace = unique_namespace("sigterm-load");
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("server.log");
    let mut command = Command::new(env!("CARGO_BIN_EXE_server-under-test"));
    command.args(["serve", "--namespace", &namespace, "--zenoh-listen", &endpoint(), "--model", "constant-velocity"]);
    command.args(["--log-interval-s", "0"]).stderr(std::fs::File::create(&log).unwrap());
    let mut server = ChildGuard::spawn("server", command).unwrap();
    server.wait_for_line(Duration::from_secs(30), |l| l.starts_with("ready")).expect("ready");
    {
        let planner = PlannerSubscriber::new(&namespace).unwrap();
        let perception =
            start_testbed("perception", &["--namespace", &namespace, "--frames", "5000", "--period-ms", "1"], false)
                .unwrap();
        perception.wait_for_line(Duration::from_secs(30), |l| l.starts_with("frame 300 ")).expect("under load");
        let status = server.stop().expect("the server stops on SIGTERM");
        assert!(status.success(), "{status:?}");
        let mut received = 0;
        while planner.receive().unwrap().is_some() {
            received += 1;
        }
        assert!(received > 0);
    }
    let text = std::fs::read_to_string(&log).unwrap();
    let last = text.lines().rev().find(|l| l.contains(" metrics ")).expect("a last metrics line");
    let field = |name: &str| -> u64 {
        let at = last.find(&format!("{name}=")).unwrap_or_else(|| panic!("{name} in {last}"));
        let rest = &last[at + name.len() + 1..];
        let digits: String =
            rest.chars().skip_while(|c| !c.is_ascii_digit()).take_while(char::is_ascii_digit).collect();
        digits.parse().unwrap()
    };
    assert!(field("received") > 300, "{last}");
    assert_eq!(field("answered"), field("received"), "every received frame answered: {last}");
    // The perception and planner are gone too now: nothing of the namespace is left.
    let deadline = Instant::now() + Duration::from_secs(5);
    while !services_of(&namespace).is_empty() {
        assert!(Instant::now() < deadline, "services left behind: {:?}", services_of(&namespace));
        std::thread::sleep(Duration::from_millis(50));
    }
}
