//! `cogtraj`: datasets, training, evaluation and pictures.

use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, Parser, Subcommand};
use cogtraj_models::data::sumo::{self, SumoSpec};
use cogtraj_models::data::windows::{Dataset, DatasetSpec};
use cogtraj_models::data::{cache, read_path, stats::Stats};
use cogtraj_models::weights;
use indicatif::{ProgressBar, ProgressStyle};

mod cli;
mod cross_validation;
mod pictures;

/// cogtraj model tools: datasets, training, evaluation, pictures.
#[derive(Debug, Parser)]
#[command(name = "cogtraj", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Datasets: generate, build, inspect.
    #[command(subcommand)]
    Data(DataCommand),
    /// Pictures.
    #[command(subcommand)]
    Plot(PlotCommand),
    /// Evaluation on the test split, by the protocol of the project's MODEL.md.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Train the cognitive network (or an ablation, or the LSTM baseline) on a dataset cache.
    Train(Box<cli::TrainArgs>),
    /// Record the SHA-256 of a weights directory's files in its model card (training does it
    /// itself; this is for weights made before, or copied by hand).
    Digest {
        /// The weights directory.
        dir: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum EvalCommand {
    /// The constant-velocity and constant-acceleration baselines on the test windows of each
    /// dataset: a markdown table of RMSE at 1..5 s, minADE, minFDE and NLL at 1..5 s.
    Baselines {
        /// `.cgds` dataset caches.
        #[arg(required = true)]
        datasets: Vec<PathBuf>,
    },
    /// Trained networks and the physics baselines on the same test windows, for every test set:
    /// one markdown table.
    Models(cli::EvalArgs),
    /// k-fold cross-validation over the maps of a real dataset: pretrained networks fine-tuned
    /// per fold, with the physics baselines, figures pooled over every window with 95 %
    /// bootstrap intervals over vehicles (markdown and JSON).
    Cv(cross_validation::CvArgs),
}

#[derive(Debug, Subcommand)]
enum PlotCommand {
    /// One recorded moment as a PNG: vehicles on the lanes, the target marked, neighbours shaded
    /// by perceived risk and aggressiveness.
    Scene {
        /// A `.cgds` dataset cache, or source files read on the fly (see `data stats`).
        dataset: PathBuf,
        /// Index of the window to draw; by default the test window with the most neighbours.
        #[arg(long)]
        window: Option<usize>,
        /// The PNG to write.
        #[arg(long, default_value = "scene.png")]
        out: PathBuf,
    },
    /// One window's history, true future and predicted modes (width by probability, 1-sigma
    /// ellipses at 1..5 s) as a PNG.
    Prediction(pictures::PredictionArgs),
    /// RMSE against horizon for several models, from the JSON of `eval cv`, as a PNG.
    Errors {
        /// `cv.json` files written by `eval cv`; their curves are drawn together.
        #[arg(required = true)]
        figures: Vec<PathBuf>,
        /// The PNG to write.
        #[arg(long, default_value = "errors.png")]
        out: PathBuf,
    },
}

#[derive(Debug, Subcommand)]
enum DataCommand {
    /// Generate mixed-autonomy highway traffic with SUMO and build its dataset cache.
    Sumo(SumoArgs),
    /// Build a dataset cache from NGSIM, HighD or CommonRoad files.
    Build(BuildArgs),
    /// Print what a dataset holds: a `.cgds` cache, or source files read on the fly.
    Stats {
        /// A `.cgds` cache, a CommonRoad `.xml` file or a directory of them, an NGSIM `.csv`, or
        /// a HighD directory (with `XX_tracks.csv` files).
        dataset: PathBuf,
    },
    /// Put the traffic of two datasets side by side: speed, acceleration, time headway, lateral
    /// speed and lane-change rate, with a Kolmogorov-Smirnov distance each (markdown and PNG).
    Compare {
        /// The first dataset (see `stats`), e.g. generated traffic.
        a: PathBuf,
        /// The second, e.g. real traffic.
        b: PathBuf,
        /// Writes `<out>.md` and `<out>.png`.
        #[arg(long, default_value = "compare")]
        out: PathBuf,
        /// What the first dataset is called in the report; by default its file name.
        #[arg(long)]
        name_a: Option<String>,
        /// What the second is called.
        #[arg(long)]
        name_b: Option<String>,
    },
}

#[derive(Debug, Args)]
struct SumoArgs {
    /// Output directory (networks, SUMO output per run, `dataset.cgds`).
    #[arg(long, default_value = "data/sumo")]
    out: PathBuf,
    /// Virtual environment holding SUMO; created and filled by pip when missing.
    #[arg(long, default_value = ".venv/sumo")]
    venv: PathBuf,
    /// `calibrated`: every road at demand levels from free flow to stop-and-go, sampled drivers
    /// (12 runs of 5 min); `free-flow`: the original generator (4 runs of 10 min on the weaving
    /// road at 6,500 veh/h, five fixed driver types). The options below override it.
    #[arg(long, default_value = "calibrated", value_parser = ["calibrated", "free-flow"])]
    preset: String,
    /// Independent runs.
    #[arg(long)]
    runs: Option<u32>,
    /// Seed of the first run.
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated seconds recorded per run (after the warm-up).
    #[arg(long)]
    seconds: Option<f64>,
    /// Simulated seconds of warm-up per run.
    #[arg(long)]
    warmup_s: Option<f64>,
    /// Road layouts, taken in turn by the runs: weave, lane-drop, on-ramp.
    #[arg(long, value_delimiter = ',')]
    roads: Option<Vec<sumo::Road>>,
    /// Mainline demand levels, vehicles per hour, taken in turn after every road.
    #[arg(long, value_delimiter = ',')]
    mainline_veh_per_hour: Option<Vec<f64>>,
    /// On-ramp demand, vehicles per hour.
    #[arg(long)]
    ramp_veh_per_hour: Option<f64>,
    #[command(flatten)]
    windows: WindowArgs,
}

impl SumoArgs {
    fn spec(&self) -> anyhow::Result<SumoSpec> {
        let base = if self.preset == "free-flow" { SumoSpec::free_flow() } else { SumoSpec::default() };
        let spec = SumoSpec {
            runs: self.runs.unwrap_or(base.runs),
            first_seed: self.seed.unwrap_or(base.first_seed),
            seconds: self.seconds.unwrap_or(base.seconds),
            warmup_s: self.warmup_s.unwrap_or(base.warmup_s),
            roads: self.roads.clone().unwrap_or_else(|| base.roads.clone()),
            mainline_veh_per_hour: self
                .mainline_veh_per_hour
                .clone()
                .unwrap_or_else(|| base.mainline_veh_per_hour.clone()),
            ramp_veh_per_hour: self.ramp_veh_per_hour.unwrap_or(base.ramp_veh_per_hour),
            ..base
        };
        if spec.runs == 0
            || spec.seconds.is_nan()
            || spec.seconds <= 0.0
            || spec.warmup_s.is_nan()
            || spec.warmup_s < 0.0
        {
            bail!("--runs and --seconds must be positive and --warmup-s not negative");
        }
        if spec.roads.is_empty() || spec.mainline_veh_per_hour.is_empty() {
            bail!("--roads and --mainline-veh-per-hour need at least one value");
        }
        if spec.mainline_veh_per_hour.iter().chain([&spec.ramp_veh_per_hour]).any(|v| !v.is_finite() || *v < 0.0) {
            bail!("demands must be finite and not negative");
        }
        Ok(spec)
    }
}

#[derive(Debug, Args)]
struct WindowArgs {
    /// A window every this many 5 Hz steps per target.
    #[arg(long, default_value_t = DatasetSpec::default().window_stride)]
    window_stride: u32,
    /// Seed of the vehicle split.
    #[arg(long, default_value_t = DatasetSpec::default().split_seed)]
    split_seed: u64,
}

impl WindowArgs {
    fn spec(&self) -> DatasetSpec {
        DatasetSpec { window_stride: self.window_stride, split_seed: self.split_seed, ..DatasetSpec::default() }
    }
}

#[derive(Debug, Args)]
struct BuildArgs {
    /// Source files or directories (see `stats`).
    #[arg(required = true)]
    sources: Vec<PathBuf>,
    /// The cache to write.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    windows: WindowArgs,
}

fn main() -> anyhow::Result<()> {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).init();
    match Cli::parse().command {
        Command::Data(DataCommand::Sumo(args)) => data_sumo(&args),
        Command::Data(DataCommand::Build(args)) => {
            let mut recordings = Vec::new();
            for source in &args.sources {
                recordings.extend(read_path(source)?);
            }
            let dataset = Dataset::build(&recordings, args.windows.spec());
            cache::save(&dataset, &args.out)?;
            println!(
                "{} windows from {} recordings written to {}",
                dataset.windows.len(),
                recordings.len(),
                args.out.display()
            );
            Ok(())
        }
        Command::Train(args) => cli::train(&args),
        Command::Digest { dir } => {
            let path = dir.join(weights::CARD_FILE);
            let mut card = weights::ModelCard::read(&path)?;
            card.record_digests(&dir)?;
            card.write(&path)?;
            for (file, digest) in &card.digests {
                println!("{digest}  {}", dir.join(file).display());
            }
            Ok(())
        }
        Command::Eval(EvalCommand::Models(args)) => cli::eval_models(&args),
        Command::Eval(EvalCommand::Baselines { datasets }) => {
            for path in &datasets {
                let dataset = cache::load(path)?;
                println!("{}, test split\n\n{}", path.display(), cli::baseline_table(&dataset));
            }
            Ok(())
        }
        Command::Plot(PlotCommand::Scene { dataset, window, out }) => {
            let dataset = pictures::load_any(&dataset)?;
            let index = match window {
                Some(i) if i < dataset.windows.len() => i,
                Some(i) => bail!("window {i} does not exist: the dataset has {} windows", dataset.windows.len()),
                None => (0..dataset.windows.len())
                    .filter(|&i| dataset.windows[i].split == cogtraj_models::data::split::Split::Test)
                    .max_by_key(|&i| dataset.windows[i].neighbours().count())
                    .ok_or_else(|| anyhow::anyhow!("the dataset has no test windows"))?,
            };
            cogtraj_models::plot::scene(&dataset, &dataset.windows[index], &out)?;
            println!("window {index} drawn to {}", out.display());
            Ok(())
        }
        Command::Plot(PlotCommand::Prediction(args)) => pictures::prediction(&args),
        Command::Plot(PlotCommand::Errors { figures, out }) => pictures::errors(&figures, &out),
        Command::Eval(EvalCommand::Cv(args)) => cross_validation::cross_validate(&args),
        Command::Data(DataCommand::Compare { a, b, out, name_a, name_b }) => {
            pictures::compare(&a, &b, &out, name_a, name_b)
        }
        Command::Data(DataCommand::Stats { dataset }) => {
            println!("{}", Stats::of(&pictures::load_any(&dataset)?));
            Ok(())
        }
    }
}

fn data_sumo(args: &SumoArgs) -> anyhow::Result<()> {
    let spec = args.spec()?;
    let bar = ProgressBar::new(u64::from(spec.runs));
    bar.set_style(
        ProgressStyle::with_template("{msg} [{bar:30}] {pos}/{len} runs, {elapsed} elapsed, eta {eta}")?
            .progress_chars("=> "),
    );
    bar.set_message("simulating");
    let recordings = sumo::generate(&spec, &args.out, &args.venv, |done| bar.set_position(u64::from(done)))?;
    bar.finish_with_message("simulated");
    let dataset = Dataset::build(&recordings, args.windows.spec());
    let path = args.out.join(format!("dataset.{}", cache::EXTENSION));
    cache::save(&dataset, &path)?;
    println!("{} windows from {} runs written to {}", dataset.windows.len(), spec.runs, path.display());
    println!("{}", Stats::of(&dataset));
    Ok(())
}
