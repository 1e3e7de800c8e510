//! `cogtraj-perf`: the load-test harness. Starts a real server (this binary's `serve`, the same
//! code as `cogtraj-server`), replays perception streams at a fixed schedule, and reports latency
//! at the planner and at zenoh subscribers, loss, sweeps, capacity and comparisons as JSON,
//! markdown and PNG. See `cogtraj_perf::load`.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Args, Parser, Subcommand};
use cogtraj_perf::load::report::{Comparison, Report, describe, machine};
use cogtraj_perf::load::run::{LoadConfig, RunResult, ServerCommand, run};
use cogtraj_perf::load::search::{CapacityGoal, Dimension, Sweep, capacity};
use cogtraj_perf::load::steal_percent;
use cogtraj_perf::load::traffic::{Recordings, TrafficSource};
use indicatif::{ProgressBar, ProgressStyle};

#[derive(Debug, Parser)]
#[command(name = "cogtraj-perf", version, about = "Load-test harness of the cogtraj server")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// One load point.
    Run {
        #[command(flatten)]
        load: LoadArgs,
        #[command(flatten)]
        out: OutArgs,
    },
    /// One dimension swept over values, everything else as given.
    Sweep {
        /// The dimension.
        #[arg(long, value_enum)]
        over: Dimension,
        /// Its values, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        values: Vec<f64>,
        #[command(flatten)]
        load: LoadArgs,
        #[command(flatten)]
        out: OutArgs,
    },
    /// The highest frame rate that keeps p99 within a budget and loss within a share.
    Capacity {
        #[command(flatten)]
        goal: GoalArgs,
        #[command(flatten)]
        load: LoadArgs,
        #[command(flatten)]
        out: OutArgs,
    },
    /// The standard report: sweeps of agents, rate, streams and subscribers, the capacity at
    /// the given scene, and the comparisons (WaitSet / busy-poll, cognitive / constant velocity,
    /// int8 / f32, features on / off), all from one base load.
    Report {
        /// Seconds measured per run of the sweeps, probes and comparisons.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Agents per frame of the base load.
        #[arg(long, default_value_t = 100)]
        agents: usize,
        /// Targets per frame of the base load.
        #[arg(long, default_value_t = 64)]
        targets: usize,
        /// Where the traffic comes from: `synthetic` or a path the loaders read.
        #[arg(long, default_value = "synthetic")]
        source: String,
        #[command(flatten)]
        goal: GoalArgs,
        #[command(flatten)]
        out: OutArgs,
    },
    /// The server itself (`cogtraj-server serve`), as the harness starts it.
    #[command(hide = true)]
    Serve {
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

/// The load of one point; every flag has the default of [`LoadConfig`].
#[derive(Debug, Args)]
struct LoadArgs {
    /// Where the traffic comes from: `synthetic`, or a `.cgds` dataset, an NGSIM `.csv`, a
    /// CommonRoad `.xml` or directory, a HighD directory.
    #[arg(long, default_value = "synthetic")]
    source: String,
    /// Frames per second per stream (1 to 1000).
    #[arg(long, default_value_t = 10.0)]
    rate_hz: f64,
    /// Agents per frame (1 to 256; recordings with fewer are tiled).
    #[arg(long, default_value_t = 100)]
    agents: usize,
    /// Targets per frame, the first agents (0: all).
    #[arg(long, default_value_t = 64)]
    targets: usize,
    /// Perception streams.
    #[arg(long, default_value_t = 1)]
    streams: u32,
    /// Send all streams' frames of a period back to back instead of staggered.
    #[arg(long)]
    burst: bool,
    /// zenoh subscribers besides the shared-memory planner.
    #[arg(long, default_value_t = 1)]
    subscribers: usize,
    /// Seconds measured.
    #[arg(long, default_value_t = 5.0)]
    seconds: f64,
    /// Seconds of warm-up before the measurement (the cognitive model needs 3 s of history).
    #[arg(long, default_value_t = 4.0)]
    warmup_s: f64,
    /// Server wait mode: `waitset` or `busy-poll`.
    #[arg(long, default_value = "waitset")]
    wait: String,
    /// Model: `cognitive`, `constant-velocity`, `constant-acceleration`.
    #[arg(long, default_value = "cognitive")]
    model: String,
    /// Precision of the cognitive engine: `int8` or `f32`.
    #[arg(long, default_value = "int8")]
    precision: String,
    /// The cognitive model's weights directory (default: the server's shipped model).
    #[arg(long, default_value = "")]
    weights: String,
    /// Features on for a physics model (the cognitive model always has them).
    #[arg(long)]
    features: bool,
    /// A set later than this counts as late, ms (0: one period).
    #[arg(long, default_value_t = 0.0)]
    late_ms: f64,
    /// Seed of the synthetic traffic.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// The server's `--cpus`: `FRAME_LOOP,HELPERS`, or `-1` for no pinning (default: the
    /// server's own default, the last two CPUs).
    #[arg(long, default_value = "", allow_hyphen_values = true)]
    server_cpus: String,
    /// The server's `--run-ahead`: run the next step's recurrences between frames.
    #[arg(long, default_value_t = true, action = clap::ArgAction::Set, value_name = "BOOL")]
    server_run_ahead: bool,
    /// The server's `--run-ahead-delay-us`: microseconds after a frame served before the work
    /// run ahead starts (default: the server's own, 2,000).
    #[arg(long)]
    server_run_ahead_delay_us: Option<u64>,
    /// The server's `--rehearse-us`: microseconds before an expected step frame at which the
    /// last step is rehearsed, 0 never (default: the server's own, 1,500).
    #[arg(long)]
    server_rehearse_us: Option<u64>,
}

impl LoadArgs {
    fn config(&self) -> LoadConfig {
        LoadConfig {
            source: TrafficSource::parse(&self.source),
            rate_hz: self.rate_hz,
            agents: self.agents,
            targets: self.targets,
            streams: self.streams,
            burst: self.burst,
            subscribers: self.subscribers,
            seconds: self.seconds,
            warmup_s: self.warmup_s,
            wait: self.wait.clone(),
            model: self.model.clone(),
            precision: self.precision.clone(),
            weights: self.weights.clone(),
            features: self.features,
            late_ms: self.late_ms,
            seed: self.seed,
            cpus: self.server_cpus.clone(),
            run_ahead: self.server_run_ahead,
            run_ahead_delay_us: self.server_run_ahead_delay_us,
            rehearse_us: self.server_rehearse_us,
        }
    }
}

#[derive(Debug, Args)]
struct GoalArgs {
    /// Highest acceptable p99 at the planner, ms.
    #[arg(long, default_value_t = 10.0)]
    budget_ms: f64,
    /// Highest acceptable share of frames lost on any path.
    #[arg(long, default_value_t = 0.001)]
    max_loss: f64,
    /// Lowest and highest frame rate searched.
    #[arg(long, num_args = 2, value_names = ["LOW", "HIGH"], default_values_t = [10.0, 1000.0])]
    range_hz: Vec<f64>,
    /// Most runs of the search.
    #[arg(long, default_value_t = 12)]
    probes: usize,
}

impl GoalArgs {
    fn goal(&self) -> CapacityGoal {
        CapacityGoal { p99_budget_ms: self.budget_ms, max_loss: self.max_loss }
    }
}

#[derive(Debug, Args)]
struct OutArgs {
    /// Directory of report.json, report.md and the PNG plots.
    #[arg(long, default_value = "target/load-report")]
    out: PathBuf,
}

/// Runs load points one after the other, with a progress bar per run.
struct Runner {
    server: ServerCommand,
    recordings: Option<(TrafficSource, Recordings)>,
}

impl Runner {
    fn new() -> anyhow::Result<Self> {
        let program = std::env::current_exe().context("locating this binary")?;
        Ok(Self { server: ServerCommand { program, prefix: Vec::new() }, recordings: None })
    }

    fn run(&mut self, config: &LoadConfig) -> anyhow::Result<RunResult> {
        if self.recordings.as_ref().is_none_or(|(s, _)| *s != config.source) {
            self.recordings = Some((config.source.clone(), config.source.load()?));
        }
        let recordings = &self.recordings.as_ref().expect("loaded above").1;
        let bar = ProgressBar::new(1000);
        bar.set_style(
            ProgressStyle::with_template("{bar:30} {percent:>3}% {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        let label = format!(
            "{} frames/s x {}, {} agents, {} {}",
            config.rate_hz, config.streams, config.agents, config.model, config.wait
        );
        bar.set_message(label);
        let result = run(config, recordings, &self.server, &|f| bar.set_position((f * 1000.0) as u64));
        bar.finish_and_clear();
        let result = result?;
        let p = result.planner();
        eprintln!(
            "{}: {} | shm p50 {:.0} p99 {:.0} us, lost {} of {} | host steal {}",
            if result.valid { "ok" } else { "INVALID" },
            describe(&result),
            p.latency.p50_us,
            p.latency.p99_us,
            p.lost,
            result.sent,
            steal_percent(result.host_steal)
        );
        Ok(result)
    }

    fn sweep(&mut self, base: &LoadConfig, dimension: Dimension, values: &[f64]) -> anyhow::Result<Sweep> {
        let mut runs = Vec::new();
        for &v in values {
            runs.push(self.run(&dimension.apply(base, v))?);
        }
        Ok(Sweep { dimension, values: values.to_vec(), runs })
    }

    fn compare(&mut self, name: &str, a: (&str, LoadConfig), b: (&str, LoadConfig)) -> anyhow::Result<Comparison> {
        let ra = self.run(&a.1)?;
        let rb = self.run(&b.1)?;
        Ok(Comparison { name: name.into(), a: (a.0.into(), ra), b: (b.0.into(), rb) })
    }
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    if let Command::Serve { .. } = cli.command {
        return cogtraj_server::cli::main_with_args(std::env::args().skip(1));
    }
    tracing_subscriber::fmt().with_writer(std::io::stderr).with_env_filter("warn,zenoh=error").init();
    let mut runner = Runner::new()?;
    let mut report = Report {
        command: std::env::args().collect::<Vec<_>>().join(" "),
        machine: machine(),
        started_unix_s: std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs()),
        ..Report::default()
    };
    let out = match &cli.command {
        Command::Run { load, out } => {
            report.runs.push(runner.run(&load.config())?);
            out
        }
        Command::Sweep { over, values, load, out } => {
            report.sweeps.push(runner.sweep(&load.config(), *over, values)?);
            out
        }
        Command::Capacity { goal, load, out } => {
            let [low, high] = goal.range_hz[..] else { bail!("--range-hz takes two rates") };
            report.capacity = Some(capacity(&load.config(), goal.goal(), (low, high), goal.probes, |c| runner.run(c))?);
            out
        }
        Command::Report { seconds, agents, targets, source, goal, out } => {
            let base = LoadConfig {
                source: TrafficSource::parse(source),
                agents: *agents,
                targets: *targets,
                seconds: *seconds,
                ..LoadConfig::default()
            };
            standard_report(&mut runner, &base, goal, &mut report)?;
            out
        }
        Command::Serve { .. } => unreachable!("handled above"),
    };
    let files = report.write(&out.out)?;
    for f in &files {
        println!("{}", f.display());
    }
    if !report.consistent() {
        bail!("the report does not balance: on some path answered + lost differs from sent");
    }
    Ok(())
}

/// The sweeps, the capacity search and the comparisons of `cogtraj-perf report`.
fn standard_report(runner: &mut Runner, base: &LoadConfig, goal: &GoalArgs, report: &mut Report) -> anyhow::Result<()> {
    report.runs.push(runner.run(&LoadConfig { streams: 16, ..base.clone() })?);
    report.sweeps.push(runner.sweep(base, Dimension::Agents, &[10.0, 50.0, 100.0, 200.0, 256.0])?);
    report.sweeps.push(runner.sweep(base, Dimension::Rate, &[10.0, 20.0, 50.0, 100.0, 200.0])?);
    report.sweeps.push(runner.sweep(base, Dimension::Streams, &[1.0, 2.0, 4.0, 8.0, 16.0])?);
    report.sweeps.push(runner.sweep(base, Dimension::Subscribers, &[0.0, 1.0, 2.0, 4.0])?);
    let [low, high] = goal.range_hz[..] else { bail!("--range-hz takes two rates") };
    report.capacity = Some(capacity(base, goal.goal(), (low, high), goal.probes, |c| runner.run(c))?);
    let with = |f: &dyn Fn(&mut LoadConfig)| {
        let mut c = base.clone();
        f(&mut c);
        c
    };
    report.comparisons.push(runner.compare(
        "server wait",
        ("WaitSet", base.clone()),
        ("busy-poll", with(&|c| c.wait = "busy-poll".into())),
    )?);
    report.comparisons.push(runner.compare(
        "model",
        ("cognitive int8", base.clone()),
        ("constant velocity", with(&|c| c.model = "constant-velocity".into())),
    )?);
    report.comparisons.push(runner.compare(
        "precision",
        ("engine int8", base.clone()),
        ("engine f32", with(&|c| c.precision = "f32".into())),
    )?);
    report.comparisons.push(runner.compare(
        "features (constant velocity)",
        (
            "features off",
            with(&|c| {
                c.model = "constant-velocity".into();
                c.features = false;
            }),
        ),
        (
            "features on",
            with(&|c| {
                c.model = "constant-velocity".into();
                c.features = true;
            }),
        ),
    )?);
    Ok(())
}
