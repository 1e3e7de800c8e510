//! `cogtraj eval cv`: k-fold cross-validation over maps, with 95 % bootstrap intervals over
//! vehicles.
//!
//! The recordings (maps) of a real dataset are dealt to `k` folds ([`folds::assign`]). For each
//! fold, every pretrained model given is fine-tuned on the other folds' maps (all their
//! windows; their validation split picks the epoch) and evaluated on every window of the fold's
//! maps, beside the physics baselines on the same windows. The folds' per-window scores are
//! pooled, so each figure is over every real window exactly once; its interval comes from
//! resampling vehicles with replacement, and every model is resampled with the same draws, so
//! the ratio of two models has an interval too.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use burn::tensor::Device;
use clap::Args;
use cogtraj_models::data::cache;
use cogtraj_models::data::folds;
use cogtraj_models::data::windows::Window;
use cogtraj_models::eval::{
    Accumulator, Interval, Intervals, Report, WindowScore, bootstrap_reports, central_95, intervals,
};
use cogtraj_models::net::input::samples;
use cogtraj_models::plot::errors::{ErrorCurve, ErrorCurves};
use cogtraj_models::train::{TrainConfig, score_samples};
use cogtraj_models::weights;
use serde::Serialize;

use crate::cli::{baselines, physics_scores, run_training};

/// `cogtraj eval cv`.
#[derive(Debug, Args)]
pub struct CvArgs {
    /// A `.cgds` cache of real recordings, one recording per map.
    #[arg(long)]
    dataset: PathBuf,
    /// Pretrained weight directories, each fine-tuned on every fold's training maps.
    weights: Vec<PathBuf>,
    /// Folds.
    #[arg(long, default_value_t = 5)]
    folds: usize,
    /// Fine-tuned weights go to `OUT/<model>/fold-<k>`; `OUT/cv.json` and `OUT/cv.md` hold the
    /// figures.
    #[arg(long, default_value = "data/cv")]
    out: PathBuf,
    /// Fine-tuning epochs per fold.
    #[arg(long, default_value_t = 8)]
    epochs: usize,
    /// Fine-tuning learning rate.
    #[arg(long, default_value_t = 3e-4)]
    learning_rate: f64,
    /// Also evaluate each pretrained model as it is, without fine-tuning.
    #[arg(long)]
    raw: bool,
    /// Use a fold's fine-tuned weights when they are already in OUT.
    #[arg(long)]
    reuse: bool,
    /// Bootstrap resamples.
    #[arg(long, default_value_t = 1000)]
    resamples: usize,
    /// Seed of fine-tuning and of the bootstrap.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

/// A window's vehicle: (recording, vehicle id).
type Vehicle = (u32, u32);

/// One model's figures.
#[derive(Debug, Serialize)]
struct ModelFigures {
    model: String,
    windows: u64,
    vehicles: usize,
    rmse: [f64; 5],
    rmse_interval: [Interval; 5],
    min_ade: f64,
    min_ade_interval: Interval,
    min_fde: f64,
    nll: [f64; 5],
    nll_interval: [Interval; 5],
    /// RMSE over constant velocity's at 1..5 s, with intervals from the same resamples.
    ratio_to_constant_velocity: [f64; 5],
    ratio_interval: [Interval; 5],
}

/// Everything `eval cv` measured, as written to `cv.json`.
#[derive(Debug, Serialize)]
struct CvFigures {
    dataset: String,
    folds: Vec<Vec<String>>,
    fold_windows: Vec<usize>,
    resamples: usize,
    fine_tuning: TrainConfig,
    models: Vec<ModelFigures>,
    errors: ErrorCurves,
}

fn name_of(dir: &Path) -> String {
    weights::ModelCard::read(&dir.join(weights::CARD_FILE))
        .map(|c| c.name)
        .unwrap_or_else(|_| dir.display().to_string())
}

fn file_name(model: &str) -> String {
    model.chars().map(|c| if c.is_ascii_alphanumeric() { c.to_ascii_lowercase() } else { '-' }).collect()
}

/// Runs `cogtraj eval cv`.
pub fn cross_validate(args: &CvArgs) -> anyhow::Result<()> {
    let dataset = cache::load(&args.dataset)?;
    if args.folds < 2 || args.folds > dataset.scenes.len() {
        bail!("--folds must be between 2 and the {} recordings of {}", dataset.scenes.len(), args.dataset.display());
    }
    let fold_of = folds::assign(&dataset, args.folds);
    let fine_tuning = TrainConfig {
        epochs: args.epochs,
        warmup_epochs: 0,
        learning_rate: args.learning_rate,
        restart_epochs: args.epochs.max(1),
        train_windows: 0,
        validation_windows: 0,
        seed: args.seed,
        every_window: true,
        ..TrainConfig::default()
    };
    // Scores per model, in model order: baselines, then each pretrained model (raw, fine-tuned).
    let mut names: Vec<String> = baselines().iter().map(|(n, _)| (*n).to_owned()).collect();
    for dir in &args.weights {
        let name = name_of(dir);
        if args.raw {
            names.push(format!("{name}, not fine-tuned"));
        }
        names.push(name);
    }
    let mut scores: Vec<Vec<(Vehicle, WindowScore)>> = vec![Vec::new(); names.len()];
    let mut fold_windows = Vec::new();
    let device = Device::flex();
    for fold in 0..args.folds {
        let test = folds::select(&dataset, &fold_of, fold, true);
        let train = folds::select(&dataset, &fold_of, fold, false);
        let windows: Vec<&Window> = test.windows.iter().collect();
        fold_windows.push(windows.len());
        tracing::info!(fold, test_windows = windows.len(), train_windows = train.windows.len(), "fold");
        let vehicles: Vec<Vehicle> = windows.iter().map(|w| (w.recording, test.target(w).vehicle)).collect();
        let mut keep = |model: usize, fold_scores: Vec<Option<WindowScore>>| {
            for (v, s) in vehicles.iter().zip(fold_scores) {
                if let Some(s) = s {
                    scores[model].push((*v, s));
                }
            }
        };
        let mut model = 0;
        for (_, baseline) in baselines() {
            keep(model, physics_scores(&test, &windows, &baseline));
            model += 1;
        }
        let test_samples = samples(&test, &windows, None, |_| {})?;
        for dir in &args.weights {
            let (pretrained, card) = weights::load(dir, &device).with_context(|| dir.display().to_string())?;
            if args.raw {
                keep(model, score_samples(&pretrained, &card.scale, &test_samples, 512, &device));
                model += 1;
            }
            let out = args.out.join(file_name(&card.name)).join(format!("fold-{fold}"));
            if !(args.reuse && out.join(weights::CARD_FILE).exists()) {
                let start = weights::load(dir, &Device::flex().autodiff())?;
                let train_cfg = TrainConfig { train_ranked_mode: card.train.train_ranked_mode, ..fine_tuning.clone() };
                let data = format!("{} without fold {fold} ({:?})", args.dataset.display(), dataset.spec);
                run_training(
                    &train,
                    data,
                    card.name.clone(),
                    card.network.clone(),
                    train_cfg,
                    Some(start),
                    &out,
                    false,
                )?;
            }
            let (tuned, tuned_card) = weights::load(&out, &device).with_context(|| out.display().to_string())?;
            keep(model, score_samples(&tuned, &tuned_card.scale, &test_samples, 512, &device));
            model += 1;
        }
    }
    let figures = figures(&names, &scores, args.resamples, args.seed);
    let folds: Vec<Vec<String>> = (0..args.folds)
        .map(|f| {
            (0..dataset.scenes.len()).filter(|&r| fold_of[r] == f).map(|r| dataset.scenes[r].name.clone()).collect()
        })
        .collect();
    let markdown = markdown(&figures, &folds, &fold_windows);
    let errors = ErrorCurves {
        title: format!(
            "{} maps, {}-fold cross-validation over maps, 95 % intervals over vehicles",
            dataset.scenes.len(),
            args.folds
        ),
        curves: figures.iter().map(|f| ErrorCurve::new(f.model.clone(), f.rmse, f.rmse_interval)).collect(),
    };
    let all = CvFigures {
        dataset: args.dataset.display().to_string(),
        folds,
        fold_windows,
        resamples: args.resamples,
        fine_tuning,
        models: figures,
        errors,
    };
    std::fs::create_dir_all(&args.out)?;
    std::fs::write(args.out.join("cv.json"), serde_json::to_string_pretty(&all)?)?;
    std::fs::write(args.out.join("cv.md"), &markdown)?;
    println!("{markdown}");
    println!("figures in {} and {}", args.out.join("cv.json").display(), args.out.join("cv.md").display());
    Ok(())
}

/// Pooled figures of every model, bootstrapped over the vehicles with the same draws for all.
fn figures(names: &[String], scores: &[Vec<(Vehicle, WindowScore)>], resamples: usize, seed: u64) -> Vec<ModelFigures> {
    // Every model's groups in one vehicle order, so that equal seeds draw equal vehicles.
    let vehicles: Vec<Vehicle> = {
        let mut all: Vec<Vehicle> = scores.iter().flatten().map(|(v, _)| *v).collect();
        all.sort_unstable();
        all.dedup();
        all
    };
    let groups = |model: &[(Vehicle, WindowScore)]| -> Vec<Accumulator> {
        let mut by: BTreeMap<Vehicle, Accumulator> = vehicles.iter().map(|v| (*v, Accumulator::default())).collect();
        for (v, s) in model {
            if let Some(acc) = by.get_mut(v) {
                acc.push(s);
            }
        }
        by.into_values().collect()
    };
    let per_model: Vec<(Report, Vec<Report>)> = scores
        .iter()
        .map(|model| {
            let g = groups(model);
            let mut all = Accumulator::default();
            g.iter().for_each(|a| all.merge(a));
            (all.report(), bootstrap_reports(&g, resamples, seed))
        })
        .collect();
    let reference = per_model.first().map(|(r, b)| (*r, b.clone()));
    names
        .iter()
        .zip(&per_model)
        .zip(scores)
        .map(|((name, (report, resampled)), model)| {
            let Intervals { rmse, min_ade, nll, .. } = intervals(resampled);
            let (ratio, ratio_interval) = match &reference {
                Some((cv, cv_resampled)) => (
                    std::array::from_fn(|h| report.rmse[h] / cv.rmse[h]),
                    std::array::from_fn(|h| {
                        central_95(resampled.iter().zip(cv_resampled).map(|(a, b)| a.rmse[h] / b.rmse[h]))
                    }),
                ),
                None => ([f64::NAN; 5], [(f64::NAN, f64::NAN); 5]),
            };
            ModelFigures {
                model: name.clone(),
                windows: report.windows,
                vehicles: model.iter().map(|(v, _)| *v).collect::<std::collections::BTreeSet<_>>().len(),
                rmse: report.rmse,
                rmse_interval: rmse,
                min_ade: report.min_ade,
                min_ade_interval: min_ade,
                min_fde: report.min_fde,
                nll: report.nll,
                nll_interval: nll,
                ratio_to_constant_velocity: ratio,
                ratio_interval,
            }
        })
        .collect()
}

fn markdown(figures: &[ModelFigures], folds: &[Vec<String>], fold_windows: &[usize]) -> String {
    let cell = |v: f64, (lo, hi): Interval| format!("{v:.2} ({lo:.2}-{hi:.2})");
    let mut out = String::from("Folds (maps dealt by window count):\n\n");
    for (k, (maps, n)) in folds.iter().zip(fold_windows).enumerate() {
        out += &format!("- fold {k}: {n} windows, {}\n", maps.join(", "));
    }
    out += "\nRMSE of the most likely mode (m), mean over every window (95 % interval over vehicles):\n\n";
    out += &format!(
        "| model | windows | vehicles | 1 s | 2 s | 3 s | 4 s | 5 s | minADE | NLL 5 s |\n|{}\n",
        " --- |".repeat(10)
    );
    for f in figures {
        let r: Vec<String> = (0..5).map(|h| cell(f.rmse[h], f.rmse_interval[h])).collect();
        out += &format!(
            "| {} | {} | {} | {} | {} | {} |\n",
            f.model,
            f.windows,
            f.vehicles,
            r.join(" | "),
            cell(f.min_ade, f.min_ade_interval),
            cell(f.nll[4], f.nll_interval[4])
        );
    }
    out += "\nRMSE over constant velocity's on the same windows (95 % interval, same resamples):\n\n";
    out += &format!("| model | 1 s | 2 s | 3 s | 4 s | 5 s |\n|{}\n", " --- |".repeat(6));
    for f in figures.iter().skip(1) {
        let r: Vec<String> = (0..5).map(|h| cell(f.ratio_to_constant_velocity[h], f.ratio_interval[h])).collect();
        out += &format!("| {} | {} |\n", f.model, r.join(" | "));
    }
    out
}
