//! The `cogtraj-server` command line: `serve`, `demo` and `config`.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Args, Parser, Subcommand};
use tracing_subscriber::EnvFilter;

use crate::Server;
use crate::config::{Backend, DEFAULT_CONFIG_TOML, ModelChoice, Precision, RawConfig, RawZenoh, WaitMode};
use crate::demo::{DemoArgs, run_demo};

/// cogtraj inference server: agent frames in over iceoryx2, multimodal trajectory predictions
/// out over iceoryx2 and zenoh.
#[derive(Debug, Parser)]
#[command(name = "cogtraj-server", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

// Parsed once at start: the size of the largest variant costs nothing.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Subcommand)]
enum Command {
    /// Serve predictions until SIGINT or SIGTERM. Prints one line `ready namespace=<ns>` on stdout
    /// once every service is open; logs go to stderr (RUST_LOG sets the level, default info).
    Serve(ServeArgs),
    /// Start a server, a synthetic highway replay, a planner and a zenoh subscriber, run for a
    /// while and print frame rate and latency percentiles of both paths.
    Demo(DemoArgs),
    /// Print the default configuration file, with every key documented.
    Config,
}

/// Flags of `serve`; each overrides the same key of the config file.
#[derive(Debug, Args, Default)]
pub struct ServeArgs {
    /// TOML config file; keys it leaves out keep their defaults (see `cogtraj-server config`).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Namespace of the services and keys.
    #[arg(long)]
    pub namespace: Option<String>,
    /// How to wait for frames.
    #[arg(long, value_enum)]
    pub wait: Option<WaitMode>,
    /// Predictor to serve.
    #[arg(long, value_enum)]
    pub model: Option<ModelChoice>,
    /// The cognitive model's weights directory (default: the shipped model).
    #[arg(long, value_name = "DIR")]
    pub weights: Option<PathBuf>,
    /// Where the cognitive network runs.
    #[arg(long, value_enum)]
    pub backend: Option<Backend>,
    /// The engine's precision.
    #[arg(long, value_enum)]
    pub precision: Option<Precision>,
    /// Threads the engine splits a frame's targets over (1 or 2).
    #[arg(long, value_name = "N")]
    pub engine_threads: Option<usize>,
    /// CPUs of the frame loop and of its helper threads, `FRAME_LOOP,HELPERS`; `-1`: no pinning
    /// (default: the last two CPUs this process may use).
    #[arg(long, value_name = "CPUS", value_delimiter = ',', allow_hyphen_values = true)]
    pub cpus: Option<Vec<i64>>,
    /// Between frames, run ahead the work of the next 5 Hz step that needs nothing from it (the
    /// cognitive engine's recurrences over past steps): `true` (default) or `false`.
    #[arg(long, value_name = "BOOL")]
    pub run_ahead: Option<bool>,
    /// Microseconds after a frame served (the first since the work last ran) before the work
    /// run ahead starts.
    #[arg(long, value_name = "US")]
    pub run_ahead_delay_us: Option<u64>,
    /// Microseconds before a stream's next expected step frame at which its last step is
    /// rehearsed, so the step's code is warm when the frame comes; 0: never.
    #[arg(long, value_name = "US")]
    pub rehearse_us: Option<u64>,
    /// Compute the cognitive features and send each target's safety and behaviour scores.
    #[arg(long)]
    pub features: bool,
    /// Nominal time between perception frames, milliseconds (for the 5 Hz feature resampling).
    #[arg(long, value_name = "MS")]
    pub frame_period_ms: Option<u64>,
    /// Raw frames of history kept per agent.
    #[arg(long, value_name = "FRAMES")]
    pub history_frames: Option<usize>,
    /// Forget agents unseen and streams silent for this long, milliseconds.
    #[arg(long, value_name = "MS")]
    pub evict_after_ms: Option<u64>,
    /// Most perception streams served at once.
    #[arg(long, value_name = "N")]
    pub max_streams: Option<usize>,
    /// Frames buffered per perception publisher before the oldest is overwritten (1 to 32).
    #[arg(long, value_name = "FRAMES")]
    pub frame_buffer: Option<usize>,
    /// Seconds between latency summaries in the log; 0 turns them off.
    #[arg(long, value_name = "SECONDS")]
    pub log_interval_s: Option<f64>,
    /// zenoh endpoint to listen on (repeatable; replaces the configured list; `none` for none).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// zenoh endpoint to connect to, e.g. a zenohd router (repeatable; replaces the list).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
    /// Publish over shared memory only.
    #[arg(long)]
    pub no_zenoh: bool,
    /// Discover zenoh peers by UDP multicast.
    #[arg(long)]
    pub multicast_scouting: bool,
    /// zenoh mode: `peer`, `client` (behind a router given with `--zenoh-connect`) or `router`.
    #[arg(long, value_name = "MODE")]
    pub zenoh_mode: Option<cogtraj_client::ZenohMode>,
}

impl ServeArgs {
    /// The configuration these flags set, on top of the config file.
    ///
    /// # Errors
    /// When the config file cannot be read or parsed.
    pub fn raw_config(&self) -> anyhow::Result<RawConfig> {
        let file = match &self.config {
            Some(path) => RawConfig::from_file(path)?,
            None => RawConfig::default(),
        };
        let list =
            |items: &[String]| (!items.is_empty()).then(|| items.iter().filter(|s| *s != "none").cloned().collect());
        let zenoh = RawZenoh {
            enabled: self.no_zenoh.then_some(false),
            listen: list(&self.zenoh_listen),
            connect: list(&self.zenoh_connect),
            multicast_scouting: self.multicast_scouting.then_some(true),
            mode: self.zenoh_mode,
            ..RawZenoh::default()
        };
        let flags = RawConfig {
            namespace: self.namespace.clone(),
            wait: self.wait,
            model: self.model,
            weights: self.weights.clone(),
            backend: self.backend,
            precision: self.precision,
            engine_threads: self.engine_threads,
            cpus: self.cpus.clone(),
            run_ahead: self.run_ahead,
            run_ahead_delay_us: self.run_ahead_delay_us,
            rehearse_us: self.rehearse_us,
            features: self.features.then_some(true),
            frame_period_ms: self.frame_period_ms,
            history_frames: self.history_frames,
            evict_after_ms: self.evict_after_ms,
            max_streams: self.max_streams,
            frame_buffer: self.frame_buffer,
            log_interval_s: self.log_interval_s,
            limits: None,
            zenoh: Some(zenoh),
        };
        Ok(file.overridden_by(flags))
    }
}

fn init_tracing() {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info,zenoh=error"));
    // Colours only on a terminal: a log redirected to a file or a journal stays plain text.
    use std::io::IsTerminal;
    let ansi = std::io::stderr().is_terminal();
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(ansi).try_init();
    // iceoryx2 logs through its own logger: only its errors, unless IOX2_LOG_LEVEL says otherwise.
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
}

/// Runs the command line of `cogtraj-server`.
///
/// # Errors
/// Whatever stopped the command, with context.
pub fn main() -> anyhow::Result<()> {
    main_with_args(std::env::args().skip(1))
}

/// Runs the command line of `cogtraj-server` on `args` (without the program name): what a
/// binary that carries the server (the load-test harness) calls to be one.
///
/// # Errors
/// Whatever stopped the command, with context.
pub fn main_with_args(args: impl IntoIterator<Item = String>) -> anyhow::Result<()> {
    let cli = Cli::parse_from(std::iter::once("cogtraj-server".to_owned()).chain(args));
    init_tracing();
    match cli.command {
        Command::Serve(args) => serve(&args),
        Command::Demo(args) => run_demo(&args),
        Command::Config => {
            print!("{DEFAULT_CONFIG_TOML}");
            Ok(())
        }
    }
}

fn serve(args: &ServeArgs) -> anyhow::Result<()> {
    let config = args.raw_config()?.validate()?;
    let namespace = config.namespace.clone();
    let mut server = Server::new(config).context("starting the server")?;
    println!("ready namespace={namespace}");
    server.run(&AtomicBool::new(false)).context("serving")?;
    Ok(())
}
