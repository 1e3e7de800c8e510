//! One load point: a fresh server, perception streams on a fixed schedule, a planner on shared
//! memory and zenoh subscribers, every prediction set timed against its frame's intended send
//! time.
//!
//! Coordinated omission: each frame is stamped with the time the schedule meant to send it, not
//! the time it went out, and latency is measured from that stamp (as wrk2 does). A sender or a
//! server that stalls therefore shows in the percentiles instead of silently lowering the load.
//! The harness times its own sends: when more than [`LATE_SEND_SHARE`] of the frames left later
//! than half a period (at least [`LATE_SEND_FLOOR`]) after their due time, the run is marked
//! invalid and its latency is not reported.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use cogtraj_client::{PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::metrics::MetricsReport;
use cogtraj_proto::{AgentState, PredictionHeader, StageTimings, now_ns};
use cogtraj_server::process::{ChildGuard, free_port};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};

use super::traffic::{Recordings, Traffic, TrafficSource};
use super::{HostTicks, StageSummary, cpu_seconds, process_cpu_seconds, summary_ns};

/// Share of frames that may leave late before a run is refused.
pub const LATE_SEND_SHARE: f64 = 0.01;
/// The least lateness that counts as missing the schedule.
pub const LATE_SEND_FLOOR: Duration = Duration::from_millis(1);

/// Everything one load point is made of; recorded in the report beside its results.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoadConfig {
    /// Where the agents come from.
    pub source: TrafficSource,
    /// Frames per second per stream.
    pub rate_hz: f64,
    /// Agents per frame (1 to 256).
    pub agents: usize,
    /// Targets per frame, the first agents of the frame (0: every agent).
    pub targets: usize,
    /// Perception streams, staggered evenly over the period unless `burst`.
    pub streams: u32,
    /// Send the frames of all streams of a period back to back.
    pub burst: bool,
    /// zenoh subscribers besides the shared-memory planner (each its own session).
    pub subscribers: usize,
    /// Seconds of measured sending (after `warmup_s`).
    pub seconds: f64,
    /// Seconds of sending before the measurement starts (not counted): the cognitive model
    /// needs 3 s of history per target before it answers with the network rather than constant
    /// velocity.
    pub warmup_s: f64,
    /// `waitset` or `busy-poll`.
    pub wait: String,
    /// `cognitive`, `constant-velocity` or `constant-acceleration`.
    pub model: String,
    /// `int8` or `f32` (cognitive model).
    pub precision: String,
    /// The cognitive model's weights directory (empty: the server's shipped model).
    #[serde(default)]
    pub weights: String,
    /// Cognitive features on (always on for the cognitive model).
    pub features: bool,
    /// A set later than this after its frame's intended send time counts as late, ms (0: one
    /// period).
    pub late_ms: f64,
    /// Seed of the synthetic traffic.
    pub seed: u64,
    /// The server's `--cpus` (`FRAME_LOOP,HELPERS`, or `-1`: not pinned); empty: its default.
    #[serde(default)]
    pub cpus: String,
    /// The server's `--run-ahead` (its default: on).
    #[serde(default = "on")]
    pub run_ahead: bool,
    /// The server's `--run-ahead-delay-us`: how long after a frame served the work run ahead
    /// starts, microseconds; `None`: the server's default.
    #[serde(default)]
    pub run_ahead_delay_us: Option<u64>,
    /// The server's `--rehearse-us`: how long before an expected step frame the last step is
    /// rehearsed, microseconds (0: not); `None`: the server's default.
    #[serde(default)]
    pub rehearse_us: Option<u64>,
}

fn on() -> bool {
    true
}

impl Default for LoadConfig {
    fn default() -> Self {
        Self {
            source: TrafficSource::Synthetic,
            rate_hz: 10.0,
            agents: 100,
            targets: 64,
            streams: 1,
            burst: false,
            subscribers: 1,
            seconds: 5.0,
            warmup_s: 4.0,
            wait: "waitset".into(),
            model: "cognitive".into(),
            precision: "int8".into(),
            weights: String::new(),
            features: true,
            late_ms: 0.0,
            seed: 7,
            cpus: String::new(),
            run_ahead: true,
            run_ahead_delay_us: None,
            rehearse_us: None,
        }
    }
}

impl LoadConfig {
    /// Refuses values the harness cannot run (or that would not stop by themselves).
    ///
    /// # Errors
    /// Naming the field and its range.
    pub fn check(&self) -> anyhow::Result<()> {
        let checks: [(bool, &str); 7] = [
            ((1.0..=1000.0).contains(&self.rate_hz), "rate must be 1 to 1000 frames/s"),
            ((1..=256).contains(&self.agents), "agents must be 1 to 256"),
            (self.targets <= self.agents, "targets must be at most agents"),
            ((1..=64).contains(&self.streams), "streams must be 1 to 64"),
            (self.subscribers <= 7, "at most 7 zenoh subscribers"),
            ((0.5..=3600.0).contains(&self.seconds), "seconds must be 0.5 to 3600"),
            ((0.0..=60.0).contains(&self.warmup_s), "warm-up must be 0 to 60 s"),
        ];
        for (ok, problem) in checks {
            if !ok {
                bail!("{problem}");
            }
        }
        if self.rate_hz * f64::from(self.streams) > 4000.0 {
            bail!("rate x streams must stay at most 4000 frames/s");
        }
        Ok(())
    }

    /// The period of one stream.
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.rate_hz)
    }

    /// Frames sent per stream in the measured interval.
    pub fn measured_frames(&self) -> u64 {
        (self.seconds * self.rate_hz).round() as u64
    }

    fn warmup_frames(&self) -> u64 {
        (self.warmup_s * self.rate_hz).round() as u64
    }

    fn late_ns(&self) -> u64 {
        if self.late_ms > 0.0 { (self.late_ms * 1e6) as u64 } else { self.period().as_nanos() as u64 }
    }
}

/// What one subscriber saw of the measured frames.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PathFigures {
    /// `shared memory` or `zenoh <k>`.
    pub path: String,
    /// Distinct measured frames answered.
    pub answered: u64,
    /// Measured frames never answered here.
    pub lost: u64,
    /// Answered later than the late threshold.
    pub late: u64,
    /// Arrived after a set of a later frame of the same stream.
    pub out_of_order: u64,
    /// The same frame answered more than once.
    pub duplicates: u64,
    /// Latency from intended send time to arrival, coordinated omission corrected.
    pub latency: StageSummary,
}

/// The whole result of one load point.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RunResult {
    /// What ran.
    pub config: LoadConfig,
    /// Whether the harness kept its schedule (else the latency figures are not to be used).
    pub valid: bool,
    /// Why not, when not.
    pub invalid_reason: Option<String>,
    /// Measured frames the schedule had (streams x rate x seconds).
    pub sent: u64,
    /// Frames the harness could not hand to shared memory (counted, part of `lost`).
    pub send_failures: u64,
    /// How late the harness sent against its schedule.
    pub send_lateness: StageSummary,
    /// Share of frames sent later than the refusal threshold.
    pub late_send_share: f64,
    /// One entry per subscriber: the planner first.
    pub paths: Vec<PathFigures>,
    /// Per-stage time of the measured frames, from the planner's set headers: receive,
    /// features, inference, and the rest of the latency (the wait before the server took the
    /// frame, publishing and delivery to the planner).
    pub stages: Vec<StageSummary>,
    /// The server's own report at the end (its counters and whole-life histograms).
    pub server: Option<MetricsReport>,
    /// CPU the harness used, as a fraction of one core over the run.
    pub harness_cores: f64,
    /// CPU the server used, as a fraction of one core over the run.
    pub server_cores: f64,
    /// Share of the time the guest's CPUs wanted to run that its host stole during the run
    /// (hypervisor steal, 0 to 1, [`super::HostTicks::steal_share`]; `None` where the kernel does
    /// not tell): the noise of a shared virtual machine, not the server's doing.
    #[serde(default)]
    pub host_steal: Option<f64>,
    /// Per measured frame at the planner: (seconds into the measurement, latency in µs).
    pub trace: Vec<(f32, f32)>,
    /// The planner's latency histogram, serialised as (percentile, µs) points.
    pub distribution: Vec<(f64, f64)>,
}

impl RunResult {
    /// The shared-memory planner's figures.
    pub fn planner(&self) -> &PathFigures {
        &self.paths[0]
    }

    /// The worst loss share over all subscribers.
    pub fn loss_share(&self) -> f64 {
        self.paths.iter().map(|p| p.lost as f64 / self.sent.max(1) as f64).fold(0.0, f64::max)
    }
}

/// One set as a subscriber received it.
#[derive(Debug, Clone, Copy)]
struct Arrival {
    stream: u32,
    sequence: u64,
    frame_ns: u64,
    at_ns: u64,
    timings: StageTimings,
}

impl Arrival {
    /// The set with header `h`, arriving now.
    fn now(h: &PredictionHeader) -> Self {
        Self {
            stream: h.stream_id,
            sequence: h.sequence,
            frame_ns: h.frame_timestamp_ns,
            at_ns: now_ns(),
            timings: h.timings,
        }
    }
}

type Arrivals = Arc<Mutex<Vec<Arrival>>>;

/// How the server is started: this binary's `serve`, the same code as `cogtraj-server`.
pub struct ServerCommand {
    /// The executable.
    pub program: std::path::PathBuf,
    /// Arguments before `serve`'s own (empty for the server itself).
    pub prefix: Vec<String>,
}

/// Runs one load point.
///
/// # Errors
/// When the server does not start, a participant cannot be created, or the traffic cannot be
/// loaded.
pub fn run(
    config: &LoadConfig,
    recordings: &Recordings,
    server: &ServerCommand,
    progress: &dyn Fn(f64),
) -> anyhow::Result<RunResult> {
    config.check()?;
    let namespace = format!("load-{}-{}", std::process::id(), now_ns() % 1_000_000_000);
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().context("finding a free loopback port")?);
    let mut command = std::process::Command::new(&server.program);
    command.args(&server.prefix);
    command.args(["serve", "--namespace", &namespace, "--zenoh-listen", &endpoint, "--log-interval-s", "0"]);
    command.args(["--wait", &config.wait, "--model", &config.model, "--precision", &config.precision]);
    command.args(["--max-streams", &config.streams.max(16).to_string()]);
    if !config.cpus.is_empty() {
        command.args(["--cpus", &config.cpus]);
    }
    if !config.run_ahead {
        command.args(["--run-ahead", "false"]);
    }
    if let Some(delay_us) = config.run_ahead_delay_us {
        command.args(["--run-ahead-delay-us", &delay_us.to_string()]);
    }
    if let Some(rehearse_us) = config.rehearse_us {
        command.args(["--rehearse-us", &rehearse_us.to_string()]);
    }
    if !config.weights.is_empty() {
        command.args(["--weights", &config.weights]);
    }
    if config.features || config.model == "cognitive" {
        let period_ms = (1000.0 / config.rate_hz).round().max(1.0).to_string();
        command.args(["--features", "--frame-period-ms", &period_ms]);
    }
    // The server's warnings and errors only: its info lines would bury the progress.
    command.env("RUST_LOG", "warn,zenoh=error");
    let mut child = ChildGuard::spawn("cogtraj-server", command).context("starting the server")?;
    child
        .wait_for_line(Duration::from_secs(30), |l| l.starts_with("ready"))
        .context("the server did not report ready within 30 s")?;
    let server_pid = child.id();

    let stop = Arc::new(AtomicBool::new(false));
    let mut arrivals: Vec<Arrivals> = Vec::new();
    let mut threads = Vec::new();
    let planner_arrivals: Arrivals = Arc::default();
    arrivals.push(Arc::clone(&planner_arrivals));
    threads.push(spawn_planner(&namespace, planner_arrivals, Arc::clone(&stop))?);
    // A session to see the server's zenoh side up; closed again, so that it adds no subscriber to
    // the measured run (another asks for the metrics at the end).
    RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint))?
        .wait_for_server(Duration::from_secs(10))
        .context("the server's zenoh side did not answer")?;
    for _ in 0..config.subscribers {
        let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint))?;
        remote.wait_for_server(Duration::from_secs(10)).context("a zenoh subscriber did not reach the server")?;
        let list: Arrivals = Arc::default();
        arrivals.push(Arc::clone(&list));
        threads.push(spawn_remote(remote, list, Arc::clone(&stop)));
    }
    // Let zenoh finish declaring the subscriptions before the first frame.
    thread::sleep(Duration::from_millis(300));

    let cpu_before = (cpu_seconds(), server_pid.and_then(process_cpu_seconds));
    let host_before = HostTicks::now();
    let wall = Instant::now();
    let send = send(config, recordings, &namespace, progress)?;
    // Drain: every set of a frame sent is in flight for at most a few periods unless lost.
    let drain_until = Instant::now() + Duration::from_secs(2).max(config.period() * 4);
    let expected = send.measured_sent;
    while Instant::now() < drain_until {
        let done = arrivals.iter().all(|a| {
            let list = a.lock().unwrap_or_else(PoisonError::into_inner);
            list.iter().filter(|x| x.frame_ns >= send.measure_from_ns).count() as u64 >= expected
        });
        if done {
            break;
        }
        thread::sleep(Duration::from_millis(20));
    }
    let elapsed = wall.elapsed().as_secs_f64();
    let harness_cores = (cpu_seconds() - cpu_before.0) / elapsed;
    let server_cores = match (cpu_before.1, server_pid.and_then(process_cpu_seconds)) {
        (Some(a), Some(b)) => (b - a) / elapsed,
        _ => f64::NAN,
    };
    let host_steal = HostTicks::steal_since(host_before);
    let server_report = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint))
        .ok()
        .and_then(|m| m.wait_for_server(Duration::from_secs(5)).ok());
    // Relaxed: the flag only tells the threads to return.
    stop.store(true, Ordering::Relaxed);
    for t in threads {
        t.join().map_err(|_| anyhow::anyhow!("a subscriber thread panicked"))??;
    }
    child.stop();

    let mut paths = Vec::new();
    let mut stages = Vec::new();
    let mut trace = Vec::new();
    let mut distribution = Vec::new();
    for (k, list) in arrivals.iter().enumerate() {
        let list = list.lock().unwrap_or_else(PoisonError::into_inner);
        let measured: Vec<&Arrival> = list.iter().filter(|a| a.frame_ns >= send.measure_from_ns).collect();
        let name = if k == 0 { "shared memory".to_string() } else { format!("zenoh {k}") };
        let figures = path_figures(&name, &measured, expected, config.late_ns());
        if k == 0 {
            stages = stage_figures(&measured);
            trace = measured
                .iter()
                .map(|a| {
                    (
                        (a.frame_ns.saturating_sub(send.measure_from_ns)) as f32 * 1e-9,
                        a.at_ns.saturating_sub(a.frame_ns) as f32 * 1e-3,
                    )
                })
                .collect();
            distribution = percentile_points(&measured);
        }
        paths.push(figures);
    }
    let threshold = (config.period() / 2).max(LATE_SEND_FLOOR).as_nanos() as u64;
    let late_sends = send.lateness_ns.iter().filter(|&&l| l > threshold).count();
    let late_send_share = late_sends as f64 / send.lateness_ns.len().max(1) as f64;
    let valid = late_send_share <= LATE_SEND_SHARE;
    let invalid_reason = (!valid).then(|| {
        format!(
            "the harness sent {:.1} % of its frames more than {:.2} ms late (at most {:.1} % allowed): the machine \
             could not keep the schedule, so this run's latency is not reported",
            late_send_share * 100.0,
            threshold as f64 * 1e-6,
            LATE_SEND_SHARE * 100.0
        )
    });
    Ok(RunResult {
        config: config.clone(),
        valid,
        invalid_reason,
        sent: expected,
        send_failures: send.failures,
        send_lateness: summary_ns("send lateness", &send.lateness_ns),
        late_send_share,
        paths,
        stages,
        server: server_report,
        harness_cores,
        server_cores,
        host_steal,
        trace,
        distribution,
    })
}

struct Sent {
    /// Frames of the measured interval that the schedule had.
    measured_sent: u64,
    /// Intended time of the first measured frame: sets of earlier frames are warm-up.
    measure_from_ns: u64,
    failures: u64,
    lateness_ns: Vec<u64>,
}

/// How long before a frame is due the sender stops sleeping and spins (at most a twentieth of
/// the period): a sleep overshoots its wake-up by 50 to 200 us on these guests, which every
/// frame's latency, measured from its due time, would carry.
const SEND_SPIN: Duration = Duration::from_micros(300);

/// Returns at `due` or just after: sleeps until `spin` before it, then spins.
fn wait_until(due: Instant, spin: Duration) {
    if let Some(wait) = due.checked_duration_since(Instant::now() + spin) {
        thread::sleep(wait);
    }
    while Instant::now() < due {
        std::hint::spin_loop();
    }
}

/// Sends every stream's frames on the schedule: frame `k` of stream `j` is due at
/// `start + k period + j period / streams` (or all streams at `start + k period` in a burst).
/// Each frame is generated and written into its loaned sample first, then sent at its due time
/// ([`wait_until`]); its lateness is how long after that time it was sent.
fn send(config: &LoadConfig, recordings: &Recordings, namespace: &str, progress: &dyn Fn(f64)) -> anyhow::Result<Sent> {
    let mut publisher = PerceptionPublisher::new(namespace, 0)?;
    let mut traffic: Vec<Traffic> =
        (0..config.streams).map(|j| Traffic::new(recordings, j, config.agents, config.seed)).collect();
    let period = config.period();
    let (warmup, measured) = (config.warmup_frames(), config.measured_frames());
    let total = warmup + measured;
    let streams = u64::from(config.streams);
    let offset = |j: u64| if config.burst { Duration::ZERO } else { period.mul_f64(j as f64 / streams as f64) };
    let start = Instant::now() + Duration::from_millis(20);
    let start_ns = now_ns() + 20_000_000;
    let measure_from_ns = start_ns + (period.as_nanos() as u64) * warmup;
    let mut agents: Vec<AgentState> = Vec::with_capacity(256);
    let (mut failures, mut lateness_ns) = (0u64, Vec::with_capacity((measured * streams) as usize));
    let dt = period.as_secs_f64();
    let spin = SEND_SPIN.min(period / 20);
    let mut ids: Vec<u32> = Vec::with_capacity(256);
    for k in 0..total {
        for j in 0..streams {
            let intended = period.mul_f64(k as f64) + offset(j);
            let due = start + intended;
            // The frame is made ready before it is due, as a perception process publishes a
            // frame it has finished; then it leaves at its due time.
            traffic[j as usize].frame(k as f64 * dt, dt, &mut agents);
            let late = || Instant::now().saturating_duration_since(due);
            let sent = (|| -> anyhow::Result<Duration> {
                let mut frame = publisher.loan()?;
                frame.stream_id = j as u32;
                frame.sequence = k;
                // The intended time, not the actual one: coordinated omission corrected.
                frame.timestamp_ns = start_ns + intended.as_nanos() as u64;
                for a in &agents {
                    frame.push(*a)?;
                }
                if config.targets > 0 {
                    ids.clear();
                    ids.extend(agents.iter().take(config.targets).map(|a| a.id));
                    frame.select_targets(&ids)?;
                }
                wait_until(due, spin);
                let lateness = late();
                frame.send()?;
                Ok(lateness)
            })();
            if k >= warmup {
                // A frame that could not be sent is as late as its failure.
                lateness_ns.push(sent.as_ref().map_or_else(|_| late(), |l| *l).as_nanos() as u64);
                failures += u64::from(sent.is_err());
            }
        }
        if k % 16 == 0 {
            progress((k + 1) as f64 / total as f64);
        }
    }
    progress(1.0);
    Ok(Sent { measured_sent: measured * streams, measure_from_ns, failures, lateness_ns })
}

fn spawn_planner(
    namespace: &str,
    arrivals: Arrivals,
    stop: Arc<AtomicBool>,
) -> anyhow::Result<thread::JoinHandle<anyhow::Result<()>>> {
    let namespace = namespace.to_owned();
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let handle = thread::spawn(move || -> anyhow::Result<()> {
        // iceoryx2 ports stay on the thread that made them.
        let planner = PlannerSubscriber::new(&namespace)?;
        let _ = ready_tx.send(());
        while !stop.load(Ordering::Relaxed) {
            if let Some(set) = planner.receive_timeout(Duration::from_millis(20))? {
                let a = Arrival::now(set.header());
                arrivals.lock().unwrap_or_else(PoisonError::into_inner).push(a);
            }
        }
        Ok(())
    });
    ready_rx.recv_timeout(Duration::from_secs(10)).context("the planner did not start")?;
    Ok(handle)
}

fn spawn_remote(
    remote: RemoteSubscriber,
    arrivals: Arrivals,
    stop: Arc<AtomicBool>,
) -> thread::JoinHandle<anyhow::Result<()>> {
    thread::spawn(move || {
        while !stop.load(Ordering::Relaxed) {
            if let Some(set) = remote.recv_timeout(Duration::from_millis(20))? {
                let a = Arrival::now(&set.header);
                arrivals.lock().unwrap_or_else(PoisonError::into_inner).push(a);
            }
        }
        Ok(())
    })
}

fn path_figures(name: &str, measured: &[&Arrival], expected: u64, late_ns: u64) -> PathFigures {
    let mut seen: HashMap<(u32, u64), ()> = HashMap::new();
    let mut highest: HashMap<u32, u64> = HashMap::new();
    let (mut duplicates, mut out_of_order, mut late) = (0, 0, 0);
    let mut latencies = Vec::with_capacity(measured.len());
    for a in measured {
        if seen.insert((a.stream, a.sequence), ()).is_some() {
            duplicates += 1;
            continue;
        }
        let top = highest.entry(a.stream).or_insert(a.sequence);
        if a.sequence < *top {
            out_of_order += 1;
        }
        *top = (*top).max(a.sequence);
        let latency = a.at_ns.saturating_sub(a.frame_ns);
        if latency > late_ns {
            late += 1;
        }
        latencies.push(latency);
    }
    let answered = seen.len() as u64;
    PathFigures {
        path: name.to_owned(),
        answered,
        lost: expected.saturating_sub(answered),
        late,
        out_of_order,
        duplicates,
        latency: summary_ns(name, &latencies),
    }
}

fn stage_figures(measured: &[&Arrival]) -> Vec<StageSummary> {
    let pick = |name: &str, f: &dyn Fn(&Arrival) -> u64| {
        let values: Vec<u64> = measured.iter().map(|a| f(a)).collect();
        summary_ns(name, &values)
    };
    vec![
        pick("receive", &|a| a.timings.receive_ns),
        pick("features", &|a| a.timings.features_ns),
        pick("inference", &|a| a.timings.inference_ns),
        pick("queueing, publish and delivery", &|a| {
            let total = a.at_ns.saturating_sub(a.frame_ns);
            total.saturating_sub(a.timings.receive_ns + a.timings.features_ns + a.timings.inference_ns)
        }),
    ]
}

/// The planner's latency distribution at the percentiles HdrHistogram's own reports print.
fn percentile_points(measured: &[&Arrival]) -> Vec<(f64, f64)> {
    let mut h: Histogram<u64> = Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid bounds");
    for a in measured {
        h.saturating_record(a.at_ns.saturating_sub(a.frame_ns).max(1));
    }
    if h.is_empty() {
        return Vec::new();
    }
    h.iter_quantiles(2).map(|v| (v.quantile_iterated_to() * 100.0, v.value_iterated_to() as f64 * 1e-3)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame never leaves before it is due, whether the wait is all sleep, ends in a spin or is
    /// all spin; one already due leaves at once.
    #[test]
    fn frames_never_leave_before_they_are_due() {
        for (ahead_us, spin_us) in [(2_000, 0), (2_000, 300), (200, 300), (0, 300)] {
            let due = Instant::now() + Duration::from_micros(ahead_us);
            wait_until(due, Duration::from_micros(spin_us));
            assert!(Instant::now() >= due, "left before due ({ahead_us} us ahead, {spin_us} us spin)");
        }
        let past = Instant::now();
        wait_until(past, SEND_SPIN);
    }
}
