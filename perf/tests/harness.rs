//! The load-test harness end to end, briefly: a real server, two seconds of traffic, the report
//! written and balanced (answered + lost = sent on every path).

use std::process::Command;

use serde_json::Value;

fn harness() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cogtraj-perf"))
}

#[test]
fn a_short_run_writes_a_balanced_report_with_plots() {
    let dir = tempfile::tempdir().unwrap();
    let out = harness()
        .args(["run", "--seconds", "2", "--warmup-s", "0.5", "--rate-hz", "20", "--agents", "30", "--targets", "10"])
        .args(["--subscribers", "1", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let report: Value = serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    let run = &report["runs"][0];
    let sent = run["sent"].as_u64().unwrap();
    assert_eq!(sent, 40, "2 s at 20 frames/s");
    let paths = run["paths"].as_array().unwrap();
    assert_eq!(paths.len(), 2, "the planner and one zenoh subscriber");
    for p in paths {
        let (answered, lost) = (p["answered"].as_u64().unwrap(), p["lost"].as_u64().unwrap());
        assert_eq!(answered + lost, sent, "{p}");
    }
    assert_eq!(run["config"]["agents"].as_u64(), Some(30));
    if run["valid"].as_bool() == Some(true) {
        assert!(run["paths"][0]["latency"]["p50_us"].as_f64().unwrap() > 0.0);
    }
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("shared memory") && md.contains("zenoh 1"), "{md}");
    // What the host took away is reported with every run (Linux tells it; other kernels not).
    assert!(md.contains("hypervisor steal") || md.contains("does not report what the host stole"), "{md}");
    if let Some(steal) = run["host_steal"].as_f64() {
        assert!((0.0..=1.0).contains(&steal), "{steal}");
    }
    for png in ["trace.png", "stages.png", "distribution.png"] {
        let bytes = std::fs::read(dir.path().join(png)).unwrap_or_default();
        assert!(bytes.starts_with(b"\x89PNG"), "{png} is a PNG");
    }
}

/// A one-second run with `flags` fails, and its error names `path`.
fn assert_refused_naming(flags: &[&str], path: &str) {
    let dir = tempfile::tempdir().unwrap();
    let out = harness().args(["run", "--seconds", "1"]).args(flags).arg("--out").arg(dir.path()).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains(path));
}

#[test]
fn a_missing_recording_is_refused_with_its_path() {
    assert_refused_naming(&["--source", "/nonexistent/us101.csv"], "/nonexistent/us101.csv");
}

/// `--weights` reaches the server, which refuses a directory without weights, naming the file.
#[test]
fn missing_weights_are_refused_with_their_path() {
    assert_refused_naming(&["--weights", "/nonexistent/weights"], "/nonexistent/weights/model.json");
}

#[test]
fn a_load_beyond_the_bounds_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let out = harness().args(["run", "--agents", "300", "--out"]).arg(dir.path()).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("agents must be 1 to 256"));
}

/// `--server-run-ahead-delay-us` reaches the server, which refuses a delay above one second,
/// naming the setting.
#[test]
fn the_run_ahead_delay_reaches_the_server() {
    assert_refused_naming(&["--server-run-ahead-delay-us", "2000000"], "run_ahead_delay_us");
}
