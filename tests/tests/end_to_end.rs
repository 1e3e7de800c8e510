//! The whole pipeline across processes: perception, server, planner (shared memory) and a zenoh
//! subscriber, each its own process; every good frame must be answered on both paths, every bad
//! input counted, and nothing left behind.

use std::collections::BTreeMap;
use std::time::Duration;

use cogtraj_client::{RemoteSubscriber, ZenohEndpoints};
mod support;

use support::{free_port, services_of, start_server, start_testbed, unique_namespace};

/// `set <seq> <ids>` lines, by sequence number.
fn sets(lines: &[String]) -> BTreeMap<u64, String> {
    lines
        .iter()
        .filter_map(|l| l.strip_prefix("set "))
        .filter_map(|l| l.split_once(' '))
        .map(|(seq, ids)| (seq.parse().expect("sequence number"), ids.to_owned()))
        .collect()
}

struct Outcome {
    /// What perception says the server must do with each frame: `answered <ids>` / `refused ..`.
    expected: BTreeMap<u64, String>,
    planner: Vec<String>,
    listener: Vec<String>,
    metrics: cogtraj_proto::metrics::MetricsReport,
}

fn run_pipeline(label: &str, server_flags: &[&str], perception_flags: &[&str], garbage: u32) -> Outcome {
    run_pipeline_with(label, server_flags, perception_flags, &[], garbage)
}

fn run_pipeline_with(
    label: &str,
    server_flags: &[&str],
    perception_flags: &[&str],
    planner_flags: &[&str],
    garbage: u32,
) -> Outcome {
    let namespace = unique_namespace(label);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().expect("free port"));
    let mut server = start_server(&namespace, &endpoint, server_flags).expect("server starts");
    let planner_args: Vec<&str> =
        ["--namespace", namespace.as_str()].into_iter().chain(planner_flags.iter().copied()).collect();
    let mut planner = start_testbed("planner", &planner_args, true).expect("planner starts");
    let garbage = garbage.to_string();
    let listener_args = ["--namespace", &namespace, "--connect", &endpoint, "--inject-garbage", &garbage];
    let mut listener = start_testbed("listener", &listener_args, true).expect("listener starts");

    let mut args = vec!["--namespace", namespace.as_str()];
    args.extend_from_slice(perception_flags);
    let mut perception = start_testbed("perception", &args, false).expect("perception starts");
    let sent = perception.collect_lines(Duration::from_secs(60));
    assert!(
        perception.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()),
        "perception failed: {sent:?}"
    );
    assert_eq!(sent.last().map(String::as_str), Some("done"), "perception stopped early: {sent:?}");

    let planner_lines = planner.collect_lines(Duration::from_secs(30));
    let listener_lines = listener.collect_lines(Duration::from_secs(30));
    assert!(planner.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "planner failed");
    assert!(listener.wait_timeout(Duration::from_secs(10)).is_some_and(|s| s.success()), "listener failed");

    let probe = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint)).expect("probe session");
    let metrics = probe.wait_for_server(Duration::from_secs(10)).expect("metrics answer");
    drop(probe);

    let status = server.stop().expect("the server exits on SIGTERM");
    assert!(status.success(), "the server exited with {status}");
    assert_eq!(services_of(&namespace), Vec::<String>::new(), "services left behind");

    let expected = sent
        .iter()
        .filter_map(|l| l.strip_prefix("frame "))
        .filter_map(|l| l.split_once(' '))
        .map(|(seq, what)| (seq.parse().expect("sequence number"), what.to_owned()))
        .collect();
    Outcome { expected, planner: planner_lines, listener: listener_lines, metrics }
}

/// Both paths got exactly the answered frames, with exactly the expected targets.
fn assert_answered_on_both_paths(outcome: &Outcome) {
    let answered: BTreeMap<u64, String> = outcome
        .expected
        .iter()
        .filter_map(|(seq, what)| what.strip_prefix("answered ").map(|ids| (*seq, ids.to_owned())))
        .collect();
    assert!(!answered.is_empty());
    assert_eq!(sets(&outcome.planner), answered, "shared-memory path");
    assert_eq!(sets(&outcome.listener), answered, "zenoh path");
    let c = outcome.metrics.counters;
    assert_eq!(c.frames_received, outcome.expected.len() as u64);
    assert_eq!(c.frames_answered, answered.len() as u64);
    assert_eq!(c.publish_failures, 0);
}

#[test]
fn every_frame_is_answered_on_both_paths_with_a_waitset() {
    let outcome = run_pipeline("waitset", &[], &["--frames", "40"], 0);
    assert_eq!(outcome.expected.len(), 40);
    assert_answered_on_both_paths(&outcome);
    let e2e = outcome.metrics.stage("end_to_end").expect("end-to-end stage");
    assert_eq!(e2e.count, 40);
    assert!(e2e.p50_us > 0.0 && e2e.p50_us <= e2e.p99_us && e2e.p99_us <= e2e.max_us);
}

#[test]
fn every_frame_is_answered_on_both_paths_when_busy_polling() {
    let outcome = run_pipeline("busypoll", &["--wait", "busy-poll"], &["--frames", "40"], 0);
    assert_answered_on_both_paths(&outcome);
}

#[test]
fn bad_input_is_counted_and_good_frames_keep_being_answered() {
    let outcome = run_pipeline("faults", &[], &["--frames", "30", "--faults"], 2);
    assert_answered_on_both_paths(&outcome);

    let refused: Vec<&str> = outcome.expected.values().filter_map(|w| w.strip_prefix("refused ")).collect();
    assert_eq!(refused, ["time-backwards", "over-capacity", "bad-target-mode"]);
    let c = outcome.metrics.counters;
    assert_eq!(c.frames_time_backwards, 1);
    assert_eq!(c.frames_over_capacity, 1);
    assert_eq!(c.frames_bad_target_mode, 1);
    assert_eq!(c.frames_too_many_streams, 0);
    // One NaN agent, one infinite agent, and a frame of six agents with an infinite lateral position.
    assert_eq!(c.agents_non_finite, 8);
    // Both copies of a duplicated id.
    assert_eq!(c.agents_duplicate_id, 2);
    assert_eq!(c.agents_unknown_kind, 1);
    assert_eq!(c.targets_unknown, 1);
    assert_eq!(c.targets_repeated, 1);

    let refused_payloads = outcome.listener.iter().filter(|l| l.starts_with("refused ")).count();
    assert_eq!(
        refused_payloads, 2,
        "the zenoh subscriber refuses foreign and truncated payloads: {:?}",
        outcome.listener
    );
}

#[test]
fn the_server_sends_behaviour_scores_when_features_are_on() {
    // Frames every 20 ms: a 5 Hz feature step completes every tenth frame.
    let outcome = run_pipeline_with(
        "features",
        &["--features", "--frame-period-ms", "20"],
        &["--frames", "40"],
        &["--print-scores"],
        0,
    );
    assert_answered_on_both_paths(&outcome);
    let bmi: Vec<f32> = outcome
        .planner
        .iter()
        .filter_map(|l| l.strip_prefix("scores "))
        .filter_map(|l| l.split_once(' ').and_then(|(_, v)| v.parse().ok()))
        .collect();
    assert_eq!(bmi.len(), 40);
    assert!(bmi.iter().all(|b| b.is_finite()));
    assert!(bmi.iter().skip(12).all(|&b| b > 0.0), "six agents within 30 m of each other have centralities: {bmi:?}");
}
