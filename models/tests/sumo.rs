//! `cogtraj data sumo` end to end from a clean machine: installs SUMO into the project's virtual
//! environment when missing, simulates a minute of traffic twice with the same seed, and checks
//! the dataset is the same both times, holds windows in every split, and keeps each vehicle in
//! one split.

use std::path::PathBuf;
use std::process::Command;

use cogtraj_models::data::cache;
use cogtraj_models::data::stats::Stats;

fn cogtraj(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cogtraj")).args(args).output().expect("cogtraj runs")
}

#[test]
fn a_minute_of_sumo_traffic_becomes_a_deterministic_dataset() {
    let venv = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../.venv/sumo");
    let dir = tempfile::tempdir().unwrap();
    let mut caches = Vec::new();
    for run in ["a", "b"] {
        let out = dir.path().join(run);
        let result = cogtraj(&[
            "data", "sumo", "--runs", "1", "--seed", "11", "--seconds", "60", "--warmup-s", "30",
            "--out", out.to_str().unwrap(), "--venv", venv.to_str().unwrap(),
        ]);
        assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
        caches.push(out.join("dataset.cgds"));
    }
    let (a, b) = (std::fs::read(&caches[0]).unwrap(), std::fs::read(&caches[1]).unwrap());
    assert!(a == b, "the same seed gave different datasets");

    let dataset = cache::load(&caches[0]).unwrap();
    let stats = Stats::of(&dataset);
    assert!(stats.vehicles > 50, "{stats}");
    assert!(stats.windows.iter().all(|&n| n > 0), "{stats}");
    assert_eq!(stats.vehicles_in_two_splits, 0);
    assert!(stats.profiles.len() == 5, "all five driver profiles appear: {stats}");

    let printed = cogtraj(&["data", "stats", caches[0].to_str().unwrap()]);
    assert!(printed.status.success());
    assert!(String::from_utf8_lossy(&printed.stdout).contains("vehicles in 2 splits  0"));
}

#[test]
fn stats_on_a_missing_file_is_a_clear_error() {
    let out = cogtraj(&["data", "stats", "/nonexistent/dataset.cgds"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/dataset.cgds"));
}
