//! The training loop and the evaluation of a trained network on a split.

use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::grad_clipping::GradientClippingConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::Device;

use super::loss::{Objective, TaskWeights, Terms};
use super::schedule::CosineRestarts;
use super::{EpochLog, TrainConfig};
use crate::data::split::Split;
use crate::data::windows::{Dataset, Window};
use crate::eval::{Report, WindowScore};
use crate::net::input::{Batch, InputScale, Sample};
use crate::net::{Network, NetworkConfig};
use crate::random::mix;
use crate::weights::{ModelCard, WeightsError};

/// Why training stopped.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// The dataset has no windows of a needed split.
    #[error("the dataset has no {0} windows")]
    NoWindows(&'static str),
    /// Features could not be computed.
    #[error(transparent)]
    Features(#[from] crate::features::FeatureError),
    /// Weights or checkpoints could not be read or written.
    #[error(transparent)]
    Weights(#[from] WeightsError),
}

/// Progress reports for a front end (the CLI draws bars).
pub trait Progress: Sync {
    /// `done` of `total` windows have their features.
    fn features(&self, done: usize, total: usize);
    /// Training step `step` of `steps` in `epoch`, with the running loss and ADE.
    fn step(&self, epoch: usize, step: usize, steps: usize, loss: f64, ade: f64);
    /// An epoch finished.
    fn epoch(&self, log: &EpochLog);
}

/// The windows of `split`, seeded-shuffled, at most `limit` (0: all); `quarter` keeps the 25 %
/// subset only.
pub fn choose_windows(dataset: &Dataset, split: Split, limit: usize, seed: u64, quarter: bool) -> Vec<&Window> {
    choose_windows_of(dataset, &[split], limit, seed, quarter)
}

/// [`choose_windows`] over the windows of several splits.
pub fn choose_windows_of<'a>(
    dataset: &'a Dataset,
    splits: &[Split],
    limit: usize,
    seed: u64,
    quarter: bool,
) -> Vec<&'a Window> {
    let mut windows: Vec<&Window> =
        dataset.windows.iter().filter(|w| splits.contains(&w.split) && (!quarter || w.quarter)).collect();
    let key = |w: &Window| mix(seed ^ (u64::from(w.recording) << 48) ^ (u64::from(w.agent) << 24) ^ w.step as u64);
    windows.sort_by_key(|w| key(w));
    if limit > 0 {
        windows.truncate(limit);
    }
    windows
}

/// The model being trained with the loss's own weights.
#[derive(Module, Debug)]
struct Trainee {
    network: Network,
    tasks: TaskWeights,
}

/// Where a run keeps its files: `model.*` (best epoch) and `checkpoint/` (last epoch).
fn checkpoint_dir(out: &Path) -> PathBuf {
    out.join("checkpoint")
}

/// Everything a run needs besides the data.
pub struct Run<'a> {
    /// The network to train.
    pub network: NetworkConfig,
    /// Training settings.
    pub train: TrainConfig,
    /// Output directory.
    pub out: &'a Path,
    /// Continue from the checkpoint in `out` when there is one.
    pub resume: bool,
    /// The model card fields describing the data and the command (filled in by the caller).
    pub card: ModelCard,
    /// Weights to start from (fine-tuning), with their card: its input scale is kept.
    pub start: Option<(Network, ModelCard)>,
}

/// Trains `run.network` on `dataset` and writes the best epoch's weights to `run.out`.
///
/// # Errors
/// [`TrainError`] when the dataset lacks windows, features fail or files cannot be written.
pub fn train(dataset: &Dataset, mut run: Run<'_>, progress: &dyn Progress) -> Result<ModelCard, TrainError> {
    let cfg = run.train.clone();
    let started = Instant::now();
    let train_splits: &[Split] = if cfg.every_window { &[Split::Train, Split::Test] } else { &[Split::Train] };
    let train_windows = choose_windows_of(dataset, train_splits, cfg.train_windows, cfg.seed, cfg.quarter);
    let validation_windows = choose_windows(dataset, Split::Validation, cfg.validation_windows, cfg.seed, false);
    if train_windows.is_empty() {
        return Err(TrainError::NoWindows("training"));
    }
    if validation_windows.is_empty() {
        return Err(TrainError::NoWindows("validation"));
    }
    let total = train_windows.len() + validation_windows.len();
    let train_samples = crate::net::input::samples(dataset, &train_windows, None, |n| progress.features(n, total))?;
    let validation_samples = crate::net::input::samples(dataset, &validation_windows, None, |n| {
        progress.features(train_windows.len() + n, total)
    })?;
    progress.features(total, total);
    let device = Device::flex().autodiff();
    device.seed(cfg.seed);
    let (network, scale) = match run.start.take() {
        Some((network, card)) => (network, card.scale),
        None => (run.network.init(&device), InputScale::fit(&train_samples, run.network.absolute_inputs())),
    };
    let mut trainee = Trainee { network, tasks: TaskWeights::new(&device) };
    let mut optimizer: ModuleOptimizer =
        AdamConfig::new().with_grad_clipping(Some(GradientClippingConfig::Norm(cfg.gradient_clip))).init();
    let steps_per_epoch = train_samples.len().div_ceil(cfg.batch_size);
    let schedule = CosineRestarts {
        max: cfg.learning_rate,
        min: cfg.min_learning_rate,
        period: cfg.restart_epochs * steps_per_epoch,
    };

    let checkpoints = checkpoint_dir(run.out);
    std::fs::create_dir_all(&checkpoints).map_err(|e| WeightsError::io(&checkpoints, e))?;
    let mut first_epoch = 0;
    let mut best: Option<f64> = None;
    let progress_file = checkpoints.join("progress.json");
    if run.resume && progress_file.exists() {
        let card = ModelCard::read(&progress_file)?;
        let weights = checkpoints.join("trainee.bpk");
        trainee = trainee.try_load_file(&weights).map_err(|e| WeightsError::record(&weights, e))?;
        optimizer =
            optimizer.load(checkpoints.join("optimizer.bpk")).map_err(|e| WeightsError::record(&checkpoints, e))?;
        first_epoch = card.epochs.len();
        best = card.best_epoch.and_then(|b| card.epochs.get(b)).map(|e| score(&e.validation_rmse));
        run.card.command = format!("{}; resumed with: {}", card.command, run.card.command);
        run.card.git_revision = format!("{} (resumed at {})", card.git_revision, run.card.git_revision);
        run.card.epochs = card.epochs;
        run.card.best_epoch = card.best_epoch;
        run.card.train_seconds = card.train_seconds;
        run.card.setup_seconds = card.setup_seconds;
    }
    // Feature computation and set-up of this process (a resumed run adds its own).
    run.card.setup_seconds += started.elapsed().as_secs_f64();
    run.card.network = run.network.clone();
    run.card.scale = scale.clone();
    run.card.train = cfg.clone();

    for epoch in first_epoch..cfg.epochs {
        let epoch_started = Instant::now();
        let objective = if epoch < cfg.warmup_epochs { Objective::Mse } else { Objective::Kendall };
        let mut order: Vec<usize> = (0..train_samples.len()).collect();
        order.sort_by_key(|&i| mix(cfg.seed.wrapping_add(epoch as u64) ^ mix(i as u64)));
        let (mut loss_sum, mut ade_sum, mut step_times) = (0.0, 0.0, Vec::with_capacity(steps_per_epoch));
        for (step, chunk) in order.chunks(cfg.batch_size).enumerate() {
            let step_started = Instant::now();
            let batch: Vec<&Sample> = chunk.iter().map(|&i| &train_samples[i]).collect();
            let batch = Batch::new(&batch, &scale, &device);
            let output = trainee.network.forward(&batch);
            let terms = Terms::new(&output, &batch, cfg.train_ranked_mode);
            let loss = terms.loss(objective, &trainee.tasks);
            let loss_value = f64::from(loss.clone().into_scalar::<f32>());
            let ade_value = f64::from(terms.ade.clone().into_scalar::<f32>());
            let grads = GradientsParams::from_grads(loss.backward(), &trainee);
            let lr = schedule.at(epoch * steps_per_epoch + step);
            trainee = optimizer.step(lr, trainee, grads);
            step_times.push(step_started.elapsed().as_secs_f64());
            loss_sum += loss_value;
            ade_sum += ade_value;
            progress.step(epoch, step + 1, steps_per_epoch, loss_sum / (step + 1) as f64, ade_sum / (step + 1) as f64);
        }
        let network = trainee.network.valid();
        let report = evaluate(&network, &scale, &validation_samples, 512, &device.clone().inner());
        step_times.sort_by(f64::total_cmp);
        let log = EpochLog {
            epoch,
            loss: loss_sum / steps_per_epoch as f64,
            train_ade: ade_sum / steps_per_epoch as f64,
            validation_rmse: report.rmse,
            validation_min_ade: report.min_ade,
            seconds: epoch_started.elapsed().as_secs_f64(),
            step_seconds: step_times.get(step_times.len() / 2).copied().unwrap_or(0.0),
        };
        progress.epoch(&log);
        run.card.epochs.push(log);
        run.card.train_seconds += epoch_started.elapsed().as_secs_f64();
        if best.is_none_or(|b| score(&report.rmse) < b) {
            best = Some(score(&report.rmse));
            run.card.best_epoch = Some(epoch);
            crate::weights::save(&network, &mut run.card, run.out)?;
        }
        trainee
            .clone()
            .save_file(checkpoints.join("trainee.bpk"))
            .map_err(|e| WeightsError::record(&checkpoints, e))?;
        optimizer.save(checkpoints.join("optimizer.bpk")).map_err(|e| WeightsError::record(&checkpoints, e))?;
        run.card.write(&progress_file)?;
    }
    run.card.write(&run.out.join(crate::weights::CARD_FILE))?;
    Ok(run.card)
}

/// What picks the best epoch: the mean validation RMSE over the five horizons.
fn score(rmse: &[f64; 5]) -> f64 {
    rmse.iter().sum::<f64>() / 5.0
}

/// The evaluation protocol's report of `network` on `samples`, in batches of `batch_size`.
pub fn evaluate(
    network: &Network,
    scale: &InputScale,
    samples: &[Sample],
    batch_size: usize,
    device: &Device,
) -> Report {
    let mut acc = crate::eval::Accumulator::default();
    for score in score_samples(network, scale, samples, batch_size, device).iter().flatten() {
        acc.push(score);
    }
    acc.report()
}

/// The score of `network` on each of `samples` (in their order; `None` for a prediction without
/// a mode), in batches of `batch_size`.
pub fn score_samples(
    network: &Network,
    scale: &InputScale,
    samples: &[Sample],
    batch_size: usize,
    device: &Device,
) -> Vec<Option<WindowScore>> {
    let mut scores = Vec::with_capacity(samples.len());
    for chunk in samples.chunks(batch_size.max(1)) {
        let refs: Vec<&Sample> = chunk.iter().collect();
        let output = network.forward(&Batch::new(&refs, scale, device));
        let origins = vec![[0.0, 0.0]; chunk.len()];
        let predictions = crate::net::to_predictions(&output, &origins, &[]);
        for (p, s) in predictions.iter().zip(chunk) {
            let future = s.future.map(|f| f.map(|[ds, dd]| crate::data::State { s: ds, d: dd, ..Default::default() }));
            scores.push(WindowScore::of(p, &future));
        }
    }
    scores
}
