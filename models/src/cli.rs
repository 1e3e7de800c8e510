//! The `train`, `eval models` and `eval baselines` commands.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, bail};
use burn::tensor::Device;
use clap::Args;
use cogtraj_models::Extrapolation;
use cogtraj_models::baseline::lane_centre;
use cogtraj_models::data::cache;
use cogtraj_models::data::split::Split;
use cogtraj_models::data::windows::{Dataset, TEST_SETS, Window};
use cogtraj_models::eval::{Accumulator, Report, WindowScore};
use cogtraj_models::net::input::{Sample, samples};
use cogtraj_models::net::lstm_baseline::LstmBaselineConfig;
use cogtraj_models::net::{CognitiveConfig, NetworkConfig, Switches};
use cogtraj_models::train::{EpochLog, Progress, Run, TrainConfig, choose_windows, evaluate};
use cogtraj_models::weights::{self, ModelCard};
use cogtraj_proto::{AgentKind, AgentState, TargetPrediction};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};

/// `cogtraj train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// A `.cgds` dataset cache.
    #[arg(long, default_value = "data/sumo/dataset.cgds")]
    dataset: PathBuf,
    /// Output directory: `model.bpk`, `model.safetensors`, `model.json`, `checkpoint/`.
    #[arg(long)]
    out: PathBuf,
    /// Name recorded in the model card; by default the output directory's name.
    #[arg(long)]
    name: Option<String>,
    /// Train ablation A-E of MODEL.md instead of the full model (F).
    #[arg(long, value_parser = parse_ablation, conflicts_with = "lstm")]
    ablation: Option<char>,
    /// Train the plain LSTM encoder-decoder baseline.
    #[arg(long)]
    lstm: bool,
    /// Token and context size of every block.
    #[arg(long, default_value_t = CognitiveConfig::new().d_model)]
    d_model: usize,
    /// Priority LSTM hidden size.
    #[arg(long, default_value_t = CognitiveConfig::new().d_priority)]
    d_priority: usize,
    /// Decoder LSTM hidden size.
    #[arg(long, default_value_t = CognitiveConfig::new().d_decoder)]
    d_decoder: usize,
    /// Decoder GroupNorm groups (must divide the decoder's hidden size).
    #[arg(long, default_value_t = CognitiveConfig::new().decoder_groups)]
    decoder_groups: usize,
    /// Start from these weights (fine-tuning): their network and input scale are kept.
    #[arg(long)]
    init_from: Option<PathBuf>,
    /// Passes over the training windows.
    #[arg(long, default_value_t = TrainConfig::default().epochs)]
    epochs: usize,
    /// MSE-only epochs first.
    #[arg(long, default_value_t = TrainConfig::default().warmup_epochs)]
    warmup_epochs: usize,
    /// Windows per batch.
    #[arg(long, default_value_t = TrainConfig::default().batch_size)]
    batch_size: usize,
    /// Learning rate at each restart.
    #[arg(long, default_value_t = TrainConfig::default().learning_rate)]
    learning_rate: f64,
    /// Epochs per cosine period.
    #[arg(long, default_value_t = TrainConfig::default().restart_epochs)]
    restart_epochs: usize,
    /// Training windows drawn at random (0: all).
    #[arg(long, default_value_t = TrainConfig::default().train_windows)]
    train_windows: usize,
    /// Validation windows drawn at random (0: all).
    #[arg(long, default_value_t = TrainConfig::default().validation_windows)]
    validation_windows: usize,
    /// Train on the 25 % subset of the training vehicles.
    #[arg(long)]
    quarter: bool,
    /// Seed of weights, windows and batch order.
    #[arg(long, default_value_t = TrainConfig::default().seed)]
    seed: u64,
    /// Also train the mode the model ranks first, besides the true maneuver's (see
    /// `train::loss`).
    #[arg(long)]
    train_ranked_mode: bool,
    /// Also train on the test split's windows (the validation split still picks the epoch):
    /// for a shipped model that should use every window.
    #[arg(long)]
    every_window: bool,
    /// Continue from `OUT/checkpoint` when it exists.
    #[arg(long)]
    resume: bool,
}

fn parse_ablation(s: &str) -> Result<char, String> {
    match s.chars().next().filter(|_| s.len() == 1).map(|c| c.to_ascii_uppercase()) {
        Some(c @ 'A'..='F') => Ok(c),
        _ => Err(format!("'{s}' is not an ablation: use one letter of A to F")),
    }
}

fn bar(multi: &MultiProgress, template: &str) -> ProgressBar {
    let bar = multi.add(ProgressBar::new(0));
    bar.set_style(
        ProgressStyle::with_template(template).unwrap_or_else(|_| ProgressStyle::default_bar()).progress_chars("=> "),
    );
    bar
}

struct Bars {
    features: ProgressBar,
    steps: ProgressBar,
}

impl Progress for Bars {
    fn features(&self, done: usize, total: usize) {
        self.features.set_length(total as u64);
        self.features.set_position(done as u64);
        if done == total {
            self.features.finish();
        }
    }

    fn step(&self, epoch: usize, step: usize, steps: usize, loss: f64, ade: f64) {
        self.steps.set_length(steps as u64);
        self.steps.set_position(step as u64);
        self.steps.set_message(format!("epoch {epoch}: loss {loss:.3}, ADE {ade:.2} m"));
    }

    fn epoch(&self, log: &EpochLog) {
        let r = log.validation_rmse;
        let line = format!(
            "epoch {}: loss {:.3}, train ADE {:.2} m, validation RMSE {:.2} / {:.2} / {:.2} / {:.2} / {:.2} m, minADE {:.2} m, {:.0} s ({:.0} ms a step)",
            log.epoch,
            log.loss,
            log.train_ade,
            r[0],
            r[1],
            r[2],
            r[3],
            r[4],
            log.validation_min_ade,
            log.seconds,
            log.step_seconds * 1e3
        );
        self.steps.suspend(|| tracing::info!("{line}"));
    }
}

fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["describe", "--always", "--dirty"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or_else(|| "unknown".into(), |o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

/// Runs `cogtraj train`.
pub fn train(args: &TrainArgs) -> anyhow::Result<()> {
    let dataset = cache::load(&args.dataset)?;
    let train = TrainConfig {
        epochs: args.epochs,
        warmup_epochs: args.warmup_epochs,
        batch_size: args.batch_size.max(1),
        learning_rate: args.learning_rate,
        restart_epochs: args.restart_epochs.max(1),
        train_windows: args.train_windows,
        validation_windows: args.validation_windows,
        quarter: args.quarter,
        seed: args.seed,
        train_ranked_mode: args.train_ranked_mode,
        every_window: args.every_window,
        ..TrainConfig::default()
    };
    anyhow::ensure!(
        args.decoder_groups > 0 && args.d_decoder.is_multiple_of(args.decoder_groups),
        "--decoder-groups {} does not divide --d-decoder {}",
        args.decoder_groups,
        args.d_decoder
    );
    let start = match &args.init_from {
        Some(dir) => Some(
            weights::load(dir, &Device::flex().autodiff()).with_context(|| format!("--init-from {}", dir.display()))?,
        ),
        None => None,
    };
    let network = match (&start, args.lstm) {
        (Some((_, card)), _) => card.network.clone(),
        (None, true) => NetworkConfig::Lstm(LstmBaselineConfig::new()),
        (None, false) => NetworkConfig::Cognitive(
            CognitiveConfig::new()
                .with_d_model(args.d_model)
                .with_d_priority(args.d_priority)
                .with_d_decoder(args.d_decoder)
                .with_decoder_groups(args.decoder_groups)
                .with_switches(Switches::ablation(args.ablation.unwrap_or('F')).unwrap_or_else(Switches::new)),
        ),
    };
    let name = args
        .name
        .clone()
        .unwrap_or_else(|| args.out.file_name().map_or_else(|| "model".into(), |n| n.to_string_lossy().into_owned()));
    let data = format!("{} ({:?})", args.dataset.display(), dataset.spec);
    let card = run_training(&dataset, data, name, network, train, start, &args.out, args.resume)?;
    println!(
        "best epoch {:?} of {}; {:.0} s of training, {:.0} s of features; weights in {}",
        card.best_epoch,
        card.epochs.len(),
        card.train_seconds,
        card.setup_seconds,
        args.out.display()
    );
    Ok(())
}

/// Trains `network` on `dataset` (described in the card as `data`) into `out`, with progress
/// bars; `start` holds the weights to fine-tune from.
#[allow(clippy::too_many_arguments)]
pub fn run_training(
    dataset: &Dataset,
    data: String,
    name: String,
    network: NetworkConfig,
    train: TrainConfig,
    start: Option<(cogtraj_models::net::Network, ModelCard)>,
    out: &std::path::Path,
    resume: bool,
) -> anyhow::Result<ModelCard> {
    let card = ModelCard {
        name,
        network: network.clone(),
        scale: cogtraj_models::net::input::InputScale::fit(&[], false),
        train: train.clone(),
        data,
        command: std::env::args().collect::<Vec<_>>().join(" "),
        git_revision: git_revision(),
        best_epoch: None,
        epochs: Vec::new(),
        train_seconds: 0.0,
        setup_seconds: 0.0,
        digests: Default::default(),
    };
    let multi = MultiProgress::new();
    let bars = Bars {
        features: bar(&multi, "features [{bar:30}] {pos}/{len} windows, {elapsed}"),
        steps: bar(&multi, "{msg} [{bar:30}] {pos}/{len} steps, eta {eta}"),
    };
    let run = Run { network, train, out, resume, card, start };
    let card = cogtraj_models::train::train(dataset, run, &bars)?;
    bars.steps.finish_and_clear();
    Ok(card)
}

/// `cogtraj eval models`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// A `.cgds` dataset cache.
    #[arg(long, default_value = "data/sumo/dataset.cgds")]
    dataset: PathBuf,
    /// Weight directories written by `cogtraj train`.
    weights: Vec<PathBuf>,
    /// Test windows drawn at random (0: all).
    #[arg(long, default_value_t = 0)]
    windows: usize,
    /// Test sets to run (complete, drop-3, drop-5, drop-8).
    #[arg(long, value_delimiter = ',', default_value = "complete,drop-3,drop-5,drop-8")]
    sets: Vec<String>,
    /// Evaluate every window of the dataset, whatever its split (for held-out maps).
    #[arg(long)]
    all_splits: bool,
    /// Also evaluate the physics baselines (constant velocity, constant acceleration, lane
    /// keeping).
    #[arg(long)]
    baselines: bool,
    /// Seed of the window choice.
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

fn row(model: &str, set: &str, r: &Report) -> String {
    let f = |v: &[f64]| v.iter().map(|x| format!("{x:.2}")).collect::<Vec<_>>().join(" | ");
    format!(
        "| {model} | {set} | {} | {} | {:.2} | {:.2} | {} |\n",
        r.windows,
        f(&r.rmse),
        r.min_ade,
        r.min_fde,
        f(&r.nll)
    )
}

/// The score of a physics baseline on each of `windows`, in their order.
pub fn physics_scores(dataset: &Dataset, windows: &[&Window], model: &Extrapolation) -> Vec<Option<WindowScore>> {
    let mut prediction = TargetPrediction::default();
    windows
        .iter()
        .map(|w| {
            let target = dataset.target(w);
            let s = target.at(w.step)?;
            let state = AgentState::new(target.vehicle, AgentKind::Unknown)
                .with_position(s.s, s.d)
                .with_velocity(s.v_s, s.v_d)
                .with_acceleration(s.a_s, s.a_d)
                .with_lane(s.lane);
            let centre = model.needs_lane_centre().then(|| {
                let now = dataset.scenes[w.recording as usize].agents.iter().filter_map(|a| a.at(w.step));
                lane_centre(s.lane, now.map(|a| (a.lane, a.d)))
            });
            model.predict_state(target.vehicle, &state, centre.flatten(), &mut prediction);
            WindowScore::of(&prediction, &dataset.future(w))
        })
        .collect()
}

fn physics(dataset: &Dataset, windows: &[&Window], model: &Extrapolation) -> Report {
    let mut acc = Accumulator::default();
    physics_scores(dataset, windows, model).iter().flatten().for_each(|s| acc.push(s));
    acc.report()
}

/// The physics baselines, with the names the tables give them.
pub fn baselines() -> [(&'static str, Extrapolation); 3] {
    [
        ("constant velocity", Extrapolation::constant_velocity()),
        ("constant acceleration", Extrapolation::constant_acceleration()),
        ("lane-keeping constant velocity", Extrapolation::lane_keeping()),
    ]
}

/// The header of every evaluation table.
fn table_header() -> String {
    format!(
        "| model | test set | windows | RMSE 1 s | 2 s | 3 s | 4 s | 5 s | minADE | minFDE | NLL 1 s | 2 s | 3 s | 4 s | 5 s |\n|{}\n",
        " --- |".repeat(15)
    )
}

/// The physics baselines on the complete test windows of `dataset`.
pub fn baseline_table(dataset: &Dataset) -> String {
    let windows: Vec<&Window> = dataset.split(Split::Test).collect();
    let mut out = table_header();
    for (name, model) in baselines() {
        out += &row(name, "complete", &physics(dataset, &windows, &model));
    }
    out
}

/// Runs `cogtraj eval models`.
pub fn eval_models(args: &EvalArgs) -> anyhow::Result<()> {
    let dataset = cache::load(&args.dataset)?;
    let windows: Vec<&Window> = if args.all_splits {
        let mut all: Vec<&Window> = Vec::new();
        for split in [Split::Train, Split::Validation, Split::Test] {
            all.extend(choose_windows(&dataset, split, 0, args.seed, false));
        }
        all
    } else {
        choose_windows(&dataset, Split::Test, args.windows, args.seed, false)
    };
    if windows.is_empty() {
        bail!("{} has no test windows", args.dataset.display());
    }
    let device = Device::flex();
    let models: Vec<_> = args
        .weights
        .iter()
        .map(|d| weights::load(d, &device).with_context(|| d.display().to_string()))
        .collect::<Result<_, _>>()?;
    let mut out = table_header();
    // Reports of models that share a name (the seeds of one variant), for the summary.
    let mut by_name: Vec<(String, String, Vec<Report>)> = Vec::new();
    for set in &args.sets {
        let Some((name, drop)) = TEST_SETS.iter().find(|(n, _)| n == set) else {
            bail!("unknown test set '{set}': use complete, drop-3, drop-5 or drop-8");
        };
        let started = Instant::now();
        let samples: Vec<Sample> = samples(&dataset, &windows, *drop, |_| {})?;
        tracing::info!(set = name, windows = samples.len(), seconds = started.elapsed().as_secs_f64(), "features");
        for (network, card) in &models {
            let report = evaluate(network, &card.scale, &samples, 512, &device);
            out += &row(&card.name, name, &report);
            match by_name.iter_mut().find(|(model, s, _)| *model == card.name && s == name) {
                Some((_, _, reports)) => reports.push(report),
                None => by_name.push((card.name.clone(), (*name).to_owned(), vec![report])),
            }
        }
        if args.baselines {
            for (model, baseline) in baselines() {
                out += &row(model, name, &physics(&dataset, &windows, &baseline));
            }
        }
    }
    if by_name.iter().any(|(_, _, reports)| reports.len() > 1) {
        out += &format!(
            "\nModels that share a name (one per seed): mean and (min-max)\n\n| model | test set | runs | RMSE 1 s | 2 s | 3 s | 4 s | 5 s | minADE | NLL 5 s |\n|{}\n",
            " --- |".repeat(10)
        );
        for (model, set, reports) in &by_name {
            let cell = |metric: &dyn Fn(&Report) -> f64| {
                let v: Vec<f64> = reports.iter().map(metric).collect();
                let mean = v.iter().sum::<f64>() / v.len() as f64;
                let (lo, hi) = v.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &x| (lo.min(x), hi.max(x)));
                format!("{mean:.2} ({lo:.2}-{hi:.2})")
            };
            let rmse: Vec<String> = (0..5).map(|h| cell(&|r: &Report| r.rmse[h])).collect();
            out += &format!(
                "| {model} | {set} | {} | {} | {} | {} |\n",
                reports.len(),
                rmse.join(" | "),
                cell(&|r: &Report| r.min_ade),
                cell(&|r: &Report| r.nll[4])
            );
        }
    }
    println!("{out}");
    Ok(())
}
