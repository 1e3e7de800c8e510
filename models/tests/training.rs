//! A short training run on synthetic traffic, end to end through `train`: it learns, keeps its
//! best epoch, reloads to the same numbers (burnpack and safetensors), trains to the same numbers
//! again from the same seed, resumes exactly, and refuses bad weight directories with clear
//! errors.

mod support;

use std::path::Path;

use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use cogtraj_models::data::split::Split;
use cogtraj_models::data::windows::{Dataset, DatasetSpec};
use cogtraj_models::net::input::samples;
use cogtraj_models::net::{CognitiveConfig, NetworkConfig};
use cogtraj_models::train::{EpochLog, Progress, Run, TrainConfig, choose_windows, evaluate, train};
use cogtraj_models::weights::{self, CARD_FILE, ModelCard, SAFETENSORS_FILE, WeightsError};
use support::synthetic;

/// burn's random generator is one per process: training runs that must be reproducible take
/// turns.
static SEEDED: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn turn() -> std::sync::MutexGuard<'static, ()> {
    SEEDED.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

struct Quiet;

impl Progress for Quiet {
    fn features(&self, _: usize, _: usize) {}
    fn step(&self, _: usize, _: usize, _: usize, _: f64, _: f64) {}
    fn epoch(&self, _: &EpochLog) {}
}

fn dataset() -> Dataset {
    Dataset::build(&[synthetic()], DatasetSpec { window_stride: 1, ..DatasetSpec::default() })
}

fn tiny() -> NetworkConfig {
    NetworkConfig::Cognitive(CognitiveConfig::new().with_d_model(8).with_d_priority(8).with_d_decoder(8).with_heads(2))
}

fn settings(epochs: usize) -> TrainConfig {
    TrainConfig {
        epochs,
        warmup_epochs: 0,
        batch_size: 32,
        train_windows: 192,
        validation_windows: 64,
        restart_epochs: 8,
        ..TrainConfig::default()
    }
}

fn run<'a>(network: NetworkConfig, train: TrainConfig, out: &'a Path, resume: bool) -> Run<'a> {
    let card = ModelCard {
        name: "smoke".into(),
        network: network.clone(),
        scale: cogtraj_models::net::input::InputScale::fit(&[], false),
        train: train.clone(),
        data: "synthetic".into(),
        command: "test".into(),
        git_revision: "test".into(),
        best_epoch: None,
        epochs: Vec::new(),
        train_seconds: 0.0,
        setup_seconds: 0.0,
        digests: Default::default(),
    };
    Run { network, train, out, resume, card, start: None }
}

#[test]
fn a_short_run_learns_and_its_best_epoch_reloads_to_the_same_numbers() {
    let _turn = turn();
    let data = dataset();
    let dir = tempfile::tempdir().unwrap();
    let card = train(&data, run(tiny(), settings(4), dir.path(), false), &Quiet).unwrap();
    assert_eq!(card.epochs.len(), 4);
    let (first, last) = (&card.epochs[0], &card.epochs[3]);
    assert!(last.loss < first.loss, "training loss fell: {} -> {}", first.loss, last.loss);
    let best = card.best_epoch.expect("a best epoch");

    let device = Device::flex();
    let (network, loaded) = weights::load(dir.path(), &device).unwrap();
    assert_eq!(loaded.best_epoch, Some(best));
    let windows = choose_windows(&data, Split::Validation, 64, 7, false);
    let validation = samples(&data, &windows, None, |_| {}).unwrap();
    let report = evaluate(&network, &loaded.scale, &validation, 512, &device);
    for (h, (got, logged)) in report.rmse.iter().zip(card.epochs[best].validation_rmse).enumerate() {
        assert!((got - logged).abs() < 1e-4, "horizon {h}: reloaded {got} vs logged {logged}");
    }

    // The safetensors export names tensors by module path and loads into a fresh network.
    let bytes = std::fs::read(dir.path().join(SAFETENSORS_FILE)).unwrap();
    let header_len = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Value = serde_json::from_slice(&bytes[8..8 + header_len]).unwrap();
    let names: Vec<&String> = header.as_object().unwrap().keys().collect();
    assert!(names.iter().any(|n| n.ends_with("priority.lstm.input.weight")), "{names:?}");
    assert!(names.iter().any(|n| n.ends_with("decoder.lateral.weight")), "{names:?}");
    let mut fresh = loaded.network.init(&device);
    fresh.load_from(&mut SafetensorsStore::from_file(dir.path().join(SAFETENSORS_FILE))).unwrap();
    let again = evaluate(&fresh, &loaded.scale, &validation, 512, &device);
    assert_eq!(again.rmse, report.rmse);
}

#[test]
fn a_resumed_run_continues_where_the_checkpoint_stopped() {
    let _turn = turn();
    let data = dataset();
    let (whole, parts) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let straight = train(&data, run(tiny(), settings(2), whole.path(), false), &Quiet).unwrap();
    train(&data, run(tiny(), settings(1), parts.path(), false), &Quiet).unwrap();
    let resumed = train(&data, run(tiny(), settings(2), parts.path(), true), &Quiet).unwrap();
    assert_eq!(resumed.epochs.iter().map(|e| e.epoch).collect::<Vec<_>>(), [0, 1]);
    let (a, b) = (&straight.epochs[1], &resumed.epochs[1]);
    assert_eq!((a.loss, a.validation_rmse), (b.loss, b.validation_rmse), "the second epoch, straight and resumed");
}

#[test]
fn the_same_seed_trains_to_the_same_numbers() {
    let _turn = turn();
    let data = dataset();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let first = train(&data, run(tiny(), settings(2), a.path(), false), &Quiet).unwrap();
    let second = train(&data, run(tiny(), settings(2), b.path(), false), &Quiet).unwrap();
    for (x, y) in first.epochs.iter().zip(&second.epochs) {
        assert_eq!((x.loss, x.train_ade, x.validation_rmse), (y.loss, y.train_ade, y.validation_rmse));
    }
}

#[test]
fn missing_or_malformed_weights_are_clear_errors() {
    let device = Device::flex();
    let dir = tempfile::tempdir().unwrap();
    let err = weights::load(dir.path(), &device).unwrap_err();
    assert!(matches!(err, WeightsError::Io { .. }) && err.to_string().contains(CARD_FILE), "{err}");
    std::fs::write(dir.path().join(CARD_FILE), "{ not json").unwrap();
    let err = weights::load(dir.path(), &device).unwrap_err();
    assert!(matches!(err, WeightsError::Card { .. }), "{err}");
}

#[test]
fn a_dataset_without_validation_windows_is_refused() {
    let mut data = dataset();
    data.windows.retain(|w| w.split != Split::Validation);
    let dir = tempfile::tempdir().unwrap();
    let err = train(&data, run(tiny(), settings(1), dir.path(), false), &Quiet).unwrap_err();
    assert_eq!(err.to_string(), "the dataset has no validation windows");
}

fn cogtraj(args: &[&std::ffi::OsStr]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_cogtraj")).args(args).output().expect("cogtraj runs")
}

/// `eval cv` over four maps in two folds: every window is scored exactly once per model, each
/// fold's fine-tuned weights are kept, every interval brackets its estimate, `plot errors`
/// draws the result, and too many folds are refused.
#[test]
fn cross_validation_scores_every_window_once_and_brackets_its_estimates() {
    let _turn = turn();
    let recordings: Vec<_> = (0..4)
        .map(|k| {
            let mut r = synthetic();
            r.name = format!("map-{k}");
            r
        })
        .collect();
    let dataset = Dataset::build(&recordings, DatasetSpec { window_stride: 4, ..DatasetSpec::default() });
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("maps.cgds");
    cogtraj_models::data::cache::save(&dataset, &cache).unwrap();
    let pretrained = dir.path().join("pretrained");
    train(&dataset, run(tiny(), settings(1), &pretrained, false), &Quiet).unwrap();
    let out = dir.path().join("cv");
    let args = |folds: &str| -> Vec<std::ffi::OsString> {
        ["eval", "cv", "--folds", folds, "--epochs", "1", "--resamples", "50", "--dataset"]
            .into_iter()
            .map(Into::into)
            .chain([cache.clone().into_os_string(), "--out".into(), out.clone().into_os_string()])
            .chain([pretrained.clone().into_os_string()])
            .collect()
    };
    let result = cogtraj(&args("2").iter().map(|a| a.as_os_str()).collect::<Vec<_>>());
    assert!(result.status.success(), "{}", String::from_utf8_lossy(&result.stderr));
    let figures: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("cv.json")).unwrap()).unwrap();
    let models = figures["models"].as_array().unwrap();
    assert_eq!(models.len(), 4, "three baselines and the model");
    for m in models {
        assert_eq!(m["windows"].as_u64().unwrap() as usize, dataset.windows.len(), "{}", m["model"]);
        for h in 0..5 {
            let (v, lo, hi) = (&m["rmse"][h], &m["rmse_interval"][h][0], &m["rmse_interval"][h][1]);
            if let (Some(v), Some(lo), Some(hi)) = (v.as_f64(), lo.as_f64(), hi.as_f64()) {
                assert!(lo <= v + 1e-9 && v <= hi + 1e-9, "{}: {lo} <= {v} <= {hi}", m["model"]);
            }
        }
    }
    let maps: Vec<&str> = figures["folds"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|f| f.as_array().unwrap())
        .map(|m| m.as_str().unwrap())
        .collect();
    assert_eq!(maps.len(), 4, "every map in exactly one fold: {maps:?}");
    assert!(out.join("smoke/fold-0/model.json").exists() && out.join("smoke/fold-1/model.json").exists());
    let png = dir.path().join("errors.png");
    let plotted = cogtraj(&[
        "plot".as_ref(),
        "errors".as_ref(),
        out.join("cv.json").as_os_str(),
        "--out".as_ref(),
        png.as_os_str(),
    ]);
    if std::path::Path::new(cogtraj_models::plot::FONT).exists() {
        assert!(plotted.status.success() && png.exists(), "{}", String::from_utf8_lossy(&plotted.stderr));
    }
    let refused = cogtraj(&args("9").iter().map(|a| a.as_os_str()).collect::<Vec<_>>());
    assert!(!refused.status.success());
    assert!(String::from_utf8_lossy(&refused.stderr).contains("--folds"));
}
