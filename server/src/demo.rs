//! `cogtraj-server demo`: the whole product on one machine for a few seconds.
//!
//! Starts this binary's `serve` as a child process, then in this process a perception replay of
//! a synthetic highway ([`HighwayScene`]), a planner reading shared memory and a remote subscriber
//! reading zenoh; prints frame rate and latency percentiles of both paths (from the frame's
//! timestamp to its prediction set's arrival), and the server's own stage percentiles.

use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Args, ValueEnum};
use cogtraj_client::{
    HighwayConfig, HighwayScene, PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints,
};
use cogtraj_proto::metrics::{MetricsReport, StageSummary};
use cogtraj_proto::now_ns;
use hdrhistogram::Histogram;

use crate::config::{Backend, ModelChoice, Precision, WaitMode};
use crate::metrics::{latency_histogram, record_ns, summarize};
use crate::process::{ChildGuard, free_port};

/// Flags of `demo`.
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// How long perception sends frames, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Frames per second sent by perception.
    #[arg(long, default_value_t = 100.0)]
    pub rate_hz: f64,
    /// Vehicles on the synthetic highway (at most 256).
    #[arg(long, default_value_t = 40)]
    pub agents: u32,
    /// Targets predicted per frame, the first vehicles of the scene (0: every vehicle).
    #[arg(long, default_value_t = 0)]
    pub targets: usize,
    /// How the server waits for frames.
    #[arg(long, value_enum, default_value_t = WaitMode::Waitset)]
    pub wait: WaitMode,
    /// Seed of the synthetic traffic.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Let the server compute the cognitive features and send the targets' scores (the
    /// cognitive model always does).
    #[arg(long)]
    pub features: bool,
    /// The predictor the server serves.
    #[arg(long, value_enum, default_value_t = ModelChoice::Cognitive)]
    pub model: ModelChoice,
    /// Where the cognitive network runs.
    #[arg(long, value_enum, default_value_t = Backend::Engine)]
    pub backend: Backend,
    /// The cognitive engine's precision.
    #[arg(long, value_enum, default_value_t = Precision::Int8)]
    pub precision: Precision,
    /// The namespace the demo's server serves (default: `demo-<pid>`, a fresh one), so other
    /// clients can join the demo.
    #[arg(long)]
    pub namespace: Option<String>,
    /// The server's zenoh listen endpoint (default: a free loopback port).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Option<String>,
}

/// What one subscriber saw.
struct PathResult {
    received: u64,
    latency: Histogram<u64>,
    /// The same latencies per minute of the run.
    minutes: Vec<Histogram<u64>>,
}

/// Length of one interval of [`PathResult::minutes`].
const MINUTE: Duration = Duration::from_secs(60);

impl PathResult {
    fn new() -> Self {
        Self { received: 0, latency: latency_histogram(), minutes: Vec::new() }
    }

    /// Records one set's latency, `elapsed` into the run.
    fn record(&mut self, latency_ns: u64, elapsed: Duration) {
        record_ns(&mut self.latency, latency_ns);
        let minute = (elapsed.as_secs() / MINUTE.as_secs()) as usize;
        while self.minutes.len() <= minute {
            self.minutes.push(latency_histogram());
        }
        record_ns(&mut self.minutes[minute], latency_ns);
        self.received += 1;
    }
}

/// Runs the demo.
///
/// # Errors
/// When the server does not start, or a participant fails.
pub fn run_demo(args: &DemoArgs) -> anyhow::Result<()> {
    if !((0.1..=3600.0).contains(&args.seconds)
        && (0.1..=10_000.0).contains(&args.rate_hz)
        && (1..=256).contains(&args.agents))
    {
        bail!("--seconds must be within 0.1 to 3600, --rate-hz within 0.1 to 10000 and --agents within 1 to 256");
    }
    let namespace = args.namespace.clone().unwrap_or_else(|| format!("demo-{}", std::process::id()));
    let endpoint = match &args.zenoh_listen {
        Some(endpoint) => endpoint.clone(),
        None => format!("tcp/127.0.0.1:{}", free_port().context("finding a free loopback port")?),
    };

    let mut command = Command::new(std::env::current_exe().context("locating this binary")?);
    command.args(["serve", "--namespace", &namespace, "--zenoh-listen", &endpoint, "--log-interval-s", "0"]);
    command.args(["--wait", if args.wait == WaitMode::BusyPoll { "busy-poll" } else { "waitset" }]);
    let model = args.model.to_possible_value().map(|v| v.get_name().to_owned()).unwrap_or_default();
    let backend = args.backend.to_possible_value().map(|v| v.get_name().to_owned()).unwrap_or_default();
    command.args(["--model", &model, "--backend", &backend, "--precision", args.precision.name()]);
    let features = args.features || args.model == ModelChoice::Cognitive;
    if features {
        let period_ms = (1000.0 / args.rate_hz).round().max(1.0).to_string();
        command.args(["--features", "--frame-period-ms", &period_ms]);
    }
    let mut server = ChildGuard::spawn("cogtraj-server", command).context("starting the server")?;
    server
        .wait_for_line(Duration::from_secs(20), |l| l.starts_with("ready"))
        .context("the server did not report ready within 20 s")?;

    let stop = Arc::new(AtomicBool::new(false));
    let planner = spawn_planner(&namespace, Arc::clone(&stop))?;
    let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint))?;
    remote.wait_for_server(Duration::from_secs(10)).context("the server's zenoh side did not answer")?;
    let remote = Arc::new(remote);
    let listener = spawn_listener(Arc::clone(&remote), Arc::clone(&stop));

    let served = match args.model {
        ModelChoice::Cognitive => format!("cognitive model on {backend}-{}", args.precision.name()),
        _ => model.clone(),
    };
    let targets =
        if args.targets == 0 { "all".to_string() } else { args.targets.min(args.agents as usize).to_string() };
    println!(
        "cogtraj demo: {} vehicles on a synthetic highway ({targets} targets), {} frames/s for {} s, server wait \
         mode {:?}, model {served}, features {}",
        args.agents,
        args.rate_hz,
        args.seconds,
        args.wait,
        if features { "on" } else { "off" }
    );
    println!("namespace {namespace}, zenoh {endpoint}: other clients can join while it runs");
    let (sent, elapsed) = replay(&namespace, args)?;
    thread::sleep(Duration::from_millis(300));
    let report = remote.metrics(Duration::from_secs(2)).context("querying the server's metrics")?;
    // Relaxed: the flag only tells the threads to return.
    stop.store(true, Ordering::Relaxed);
    let planner = planner.join().map_err(|_| anyhow::anyhow!("the planner thread panicked"))??;
    let listener = listener.join().map_err(|_| anyhow::anyhow!("the listener thread panicked"))??;
    let status = server.stop();

    print_results(sent, elapsed, &planner, &listener, &report);
    match status {
        Some(s) if s.success() => Ok(()),
        other => bail!("the server did not exit cleanly: {other:?}"),
    }
}

fn spawn_planner(
    namespace: &str,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<thread::JoinHandle<anyhow::Result<PathResult>>> {
    let namespace = namespace.to_owned();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = thread::spawn(move || -> anyhow::Result<PathResult> {
        // iceoryx2 ports stay on the thread that made them.
        let planner = PlannerSubscriber::new(&namespace)?;
        let _ = ready_tx.send(());
        let (mut result, start) = (PathResult::new(), Instant::now());
        while !stop.load(Ordering::Relaxed) {
            if let Some(set) = planner.receive_timeout(Duration::from_millis(50))? {
                result.record(now_ns().saturating_sub(set.header().frame_timestamp_ns), start.elapsed());
            }
        }
        Ok(result)
    });
    ready_rx.recv_timeout(Duration::from_secs(10)).context("the planner did not start")?;
    Ok(handle)
}

fn spawn_listener(
    remote: Arc<RemoteSubscriber>,
    stop: Arc<AtomicBool>,
) -> thread::JoinHandle<anyhow::Result<PathResult>> {
    thread::spawn(move || {
        let (mut result, start) = (PathResult::new(), Instant::now());
        while !stop.load(Ordering::Relaxed) {
            if let Some(set) = remote.recv_timeout(Duration::from_millis(50))? {
                result.record(now_ns().saturating_sub(set.header.frame_timestamp_ns), start.elapsed());
            }
        }
        Ok(result)
    })
}

/// Sends the synthetic highway at the requested rate; returns frames sent and the time taken.
fn replay(namespace: &str, args: &DemoArgs) -> anyhow::Result<(u64, Duration)> {
    let mut perception = PerceptionPublisher::new(namespace, 0)?;
    let mut scene =
        HighwayScene::new(HighwayConfig { vehicles: args.agents, seed: args.seed, ..HighwayConfig::default() });
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let frames = (args.seconds * args.rate_hz).round() as u64;
    let start = Instant::now();
    for k in 0..frames {
        // An absolute schedule: a late frame does not delay the ones after it.
        let due = start + period.mul_f64(k as f64);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            thread::sleep(wait);
        }
        scene.step(period.as_secs_f32());
        let mut frame = perception.loan()?;
        for agent in scene.agents() {
            frame.push(*agent)?;
        }
        if args.targets > 0 {
            let ids: Vec<u32> = scene.agents().take(args.targets).map(|a| a.id).collect();
            frame.select_targets(&ids)?;
        }
        frame.send()?;
    }
    Ok((frames, start.elapsed()))
}

fn print_results(sent: u64, elapsed: Duration, planner: &PathResult, listener: &PathResult, report: &MetricsReport) {
    let rate = sent as f64 / elapsed.as_secs_f64();
    println!(
        "frames sent {sent} in {:.2} s ({rate:.1} frames/s); answered {} of them",
        elapsed.as_secs_f64(),
        report.counters.frames_answered
    );
    println!("\nlatency from frame timestamp to prediction set received, microseconds:");
    print_header("path");
    print_row(&summarize("shared memory", &planner.latency));
    print_row(&summarize("zenoh", &listener.latency));
    if planner.minutes.len() > 1 {
        println!("\nshared memory latency per minute of the run, microseconds:");
        print_header("minute");
        for (k, minute) in planner.minutes.iter().enumerate() {
            print_row(&summarize(&format!("{}", k + 1), minute));
        }
    }
    let c = &report.counters;
    println!(
        "\nserver counters: received {}, missed {}, answered {}, refused {}, publish failures {}, \
         targets by constant velocity {}",
        c.frames_received,
        c.frames_missed,
        c.frames_answered,
        c.frames_over_capacity
            + c.frames_time_backwards
            + c.frames_clock_ahead
            + c.frames_bad_target_mode
            + c.frames_too_many_streams,
        c.publish_failures,
        c.targets_fallback
    );
    println!("\nserver stages ({}), microseconds:", report.model);
    print_header("stage");
    for stage in &report.stages {
        print_row(stage);
    }
    if planner.received != sent || listener.received != sent {
        println!(
            "\nnote: {} of {sent} sets reached the planner and {} the zenoh subscriber",
            planner.received, listener.received
        );
    }
}

fn print_header(first: &str) {
    println!("{first:<14} {:>7} {:>9} {:>9} {:>9} {:>9} {:>9}", "count", "p50", "p90", "p99", "p99.9", "max");
}

fn print_row(s: &StageSummary) {
    println!(
        "{:<14} {:>7} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
        s.stage, s.count, s.p50_us, s.p90_us, s.p99_us, s.p999_us, s.max_us
    );
}
