//! `cogtraj data sumo` end to end from a clean machine: installs SUMO into the project's virtual
//! environment when missing, simulates a minute of traffic twice with the same seed, and checks
//! the dataset is the same both times, holds windows in every split, and keeps each vehicle in
//! one split.

mod support;

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

use cogtraj_models::data::cache;
use cogtraj_models::data::stats::Stats;
use cogtraj_models::data::sumo::{self, SumoSpec};
use cogtraj_models::data::windows::{Dataset, DatasetSpec, Drop};

/// The tests of this file share one SUMO installation: the first installs it, the others wait.
static SUMO: Mutex<()> = Mutex::new(());

fn venv() -> PathBuf {
    cogtraj_proto::package_dir!().join("../.venv/sumo")
}

fn cogtraj(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cogtraj")).args(args).output().expect("cogtraj runs")
}

#[test]
fn a_minute_of_sumo_traffic_becomes_a_deterministic_dataset() {
    let _installing = SUMO.lock().unwrap_or_else(|e| e.into_inner());
    let venv = venv();
    let dir = tempfile::tempdir().unwrap();
    let mut caches = Vec::new();
    for run in ["a", "b"] {
        let out = dir.path().join(run);
        let result = cogtraj(&[
            "data",
            "sumo",
            "--runs",
            "1",
            "--seed",
            "11",
            "--seconds",
            "60",
            "--warmup-s",
            "30",
            "--out",
            out.to_str().unwrap(),
            "--venv",
            venv.to_str().unwrap(),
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

    // The baselines' errors grow with the horizon.
    let eval = cogtraj(&["eval", "baselines", caches[0].to_str().unwrap()]);
    assert!(eval.status.success(), "{}", String::from_utf8_lossy(&eval.stderr));
    let table = String::from_utf8_lossy(&eval.stdout).into_owned();
    let row = table.lines().find(|l| l.starts_with("| constant velocity")).expect("a constant-velocity row");
    let rmse: Vec<f64> = row.split('|').skip(4).take(5).map(|x| x.trim().parse().unwrap()).collect();
    assert!(rmse.windows(2).all(|w| w[0] < w[1]), "{row}");
}

#[test]
fn stats_on_a_missing_file_is_a_clear_error() {
    let out = cogtraj(&["data", "stats", "/nonexistent/dataset.cgds"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/dataset.cgds"));
}

#[test]
fn online_features_equal_offline_features_on_sumo_traffic() {
    let recordings = {
        let _installing = SUMO.lock().unwrap_or_else(|e| e.into_inner());
        let dir = tempfile::tempdir().unwrap();
        let spec = SumoSpec { runs: 1, first_seed: 5, seconds: 45.0, warmup_s: 30.0, ..SumoSpec::default() };
        sumo::generate(&spec, dir.path(), &venv(), |_| {}).expect("SUMO runs")
    };
    let dataset = Dataset::build(&recordings, DatasetSpec { window_stride: 3, ..DatasetSpec::default() });
    let c = support::replay(&dataset, None);
    assert!(c.windows == dataset.windows.len() && c.windows > 500, "{c:?}");
    assert!(c.max_abs_diff <= 1e-5, "max difference {}", c.max_abs_diff);
    let c = support::replay(&dataset, Some((Drop::new(8).unwrap(), 12)));
    assert!(c.windows > 100 && c.max_abs_diff <= 1e-5, "drop-8: {c:?}");
}
