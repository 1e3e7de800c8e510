//! [`Server`]: the frame loop. Wait for frames, admit them, update the scene, predict, publish.

use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, MutexGuard, PoisonError};
use std::time::{Duration, Instant};

use cogtraj_client::services::Opening;
use cogtraj_client::{ClientError, services};
use cogtraj_models::data::State;
use cogtraj_models::features::scores::target_scores;
use cogtraj_models::features::stream::StreamFeatures;
use cogtraj_models::{CognitivePredictor, Extrapolation, Frame, Predictor, Scene, rehearse_step};
use cogtraj_proto::{
    AgentFrame, BehaviourScores, ModelId, PredictionHeader, SafetyScores, StageTimings, TargetPrediction, names, now_ns,
};
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use tracing::{debug, info, warn};
use zenoh::Wait;

use crate::ServerError;
use crate::admission::{Admission, FrameRejection};
use crate::config::{ModelChoice, ServerConfig, WaitMode};
use crate::metrics::{Metrics, Stage, enter};
use crate::outputs::{Outputs, PublishError, open_session};

/// How long the loop sleeps at most before looking at the shutdown flag and housekeeping.
const TICK: Duration = Duration::from_millis(50);

/// One perception stream's state.
struct Stream {
    scene: Scene,
    last_timestamp_ns: u64,
    last_frame_at: Instant,
    /// The cognitive features, when configured, and each target's scores at the last 5 Hz step.
    features: Option<StreamFeatures>,
    scores: HashMap<u32, (SafetyScores, BehaviourScores)>,
    /// The sequence number of the stream's last frame that reached the server (admitted or not).
    last_sequence: u64,
    /// Frames in a row refused as behind the stream's last time.
    behind_in_a_row: u32,
    /// When its next step frame is expected, and what rehearsing its last step reads.
    rehearsal: Rehearsal,
}

/// What the frame loop needs to rehearse a stream's last 5 Hz step before its next step frame
/// ([`Engine::rehearse`]).
struct Rehearsal {
    /// When the next frame that completes a step is expected: one step after the last one
    /// arrived (perception is periodic), `None` once rehearsed for or when none is expected.
    due: Option<Instant>,
    /// The targets of the last step frame (room for the most a frame holds, so keeping them
    /// never allocates).
    targets: Vec<u32>,
}

/// When the frame loop starts rehearsing for a step frame `due`, `lead` being the configured
/// `rehearse`: a millisecond earlier still, since the WaitSet wakes up to a millisecond late.
fn rehearsal_start(due: Instant, lead: Duration) -> Instant {
    due.checked_sub(lead + Duration::from_millis(1)).unwrap_or(due)
}

/// When a rehearsal for a step frame `due` stops at the latest: shortly before the frame is
/// expected, so that the CPUs are free for the perception process that sends it (on a machine
/// of two cores, rehearsing up to the frame delayed the sender by up to a millisecond).
fn rehearsal_end(due: Instant) -> Instant {
    due.checked_sub(Duration::from_micros(250)).unwrap_or(due)
}

/// A 5 Hz step.
const STEP: Duration = Duration::from_nanos(cogtraj_models::features::stream::STEP_NS);

/// Frames in a row behind a stream's last time after which the stream starts afresh from the
/// last of them: one glitched timestamp (or a second sender on the same id) costs at most this
/// many frames instead of locking the stream out until it is evicted.
pub const RESET_AFTER_BEHIND: u32 = 3;

/// Everything the loop needs per frame, apart from the input ports.
struct Engine {
    streams: HashMap<u32, Stream>,
    admission: Admission,
    predictor: Box<dyn Predictor>,
    model: ModelId,
    predictions: Vec<TargetPrediction>,
    outputs: Outputs,
    metrics: Arc<Mutex<Metrics>>,
    history_frames: usize,
    evict_after: Duration,
    max_streams: usize,
    /// `Some(frame period)`: compute features and scores.
    features: Option<Duration>,
    /// Reused buffer of the admitted agents as feature states.
    feature_states: Vec<(u32, State)>,
    /// Whether the predictor reads the features and fills the targets' scores itself.
    predictor_scores: bool,
    /// How long after a frame served [`Engine::between_frames`] runs the predictor's work
    /// ahead; `None`: never.
    run_ahead: Option<Duration>,
    /// When that work is due: set by the first frame served since the predictor was last asked
    /// (later frames do not push it back, so a busy server still gets to it), cleared once the
    /// predictor had nothing more to do or frames came in.
    ahead_due: Option<Instant>,
    /// How long before a stream's expected step frame its last step is rehearsed; `None`: never.
    rehearse: Option<Duration>,
}

/// The cogtraj server: subscribes to agent frames, answers each with a prediction set.
pub struct Server {
    config: ServerConfig,
    subscriber: Subscriber<ipc::Service, AgentFrame, ()>,
    listener: Listener<ipc::Service>,
    engine: Engine,
    last_log: Instant,
    // Kept alive for as long as the server runs; dropped after the ports above.
    _queryable: Option<zenoh::query::Queryable<()>>,
    _session: Option<zenoh::Session>,
    node: Node<ipc::Service>,
}

fn lock(metrics: &Mutex<Metrics>) -> MutexGuard<'_, Metrics> {
    // A panic while holding the lock leaves plain counters behind: still worth reporting.
    metrics.lock().unwrap_or_else(PoisonError::into_inner)
}

/// The predictor a configuration names.
///
/// # Errors
/// [`ServerError::Model`] when the cognitive model's weights cannot be loaded (the message names
/// the file and the problem).
pub fn predictor_for(config: &ServerConfig) -> Result<Box<dyn Predictor>, ServerError> {
    Ok(match config.model {
        ModelChoice::ConstantVelocity => Box::new(Extrapolation::constant_velocity()),
        ModelChoice::ConstantAcceleration => Box::new(Extrapolation::constant_acceleration()),
        ModelChoice::Cognitive => {
            let spec = &config.cognitive;
            Box::new(CognitivePredictor::load(&spec.weights, spec.backend, spec.precision)?.with_threads(spec.threads))
        }
    })
}

impl Server {
    /// Opens every service and port; the server is ready for frames when this returns.
    ///
    /// # Errors
    /// [`ServerError`] when a service, port or the zenoh session cannot be created.
    pub fn new(config: ServerConfig) -> Result<Self, ServerError> {
        // Before the predictor starts the engine's helper (and before the first features start
        // the shared one), so that both pin themselves.
        cogtraj_models::helper::pin_helpers_to(config.cpus.map(|p| p.helpers));
        let predictor = predictor_for(&config)?;
        let model = predictor.model_id();
        let predictor_needs_features = predictor.needs_features();
        let metrics = Arc::new(Mutex::new(Metrics::new(model.as_str())));
        let node = services::node("cogtraj-server")?;
        let agents = names::agents_service(&config.namespace);
        let require = Opening::Require(&config.limits);
        let subscriber = services::agents(&node, &config.namespace, require)?
            .subscriber_builder()
            .buffer_size(config.frame_buffer)
            .create()
            .map_err(ClientError::ipc("create a subscriber", &agents))?;
        let listener = services::listener(&node, &agents, require)?;

        let session = config.zenoh.as_ref().map(open_session).transpose()?;
        let queryable = match &session {
            Some(session) => Some(declare_metrics(session, &config.namespace, Arc::clone(&metrics))?),
            None => None,
        };
        let outputs = Outputs::new(&node, &config.namespace, &config.limits, session.as_ref(), config.ros2_domain)?;
        let engine = Engine {
            streams: HashMap::new(),
            admission: Admission::new(),
            predictor,
            model,
            // Allocated and zeroed once; predictors reset the slots they use (see Predictor::predict).
            predictions: vec![TargetPrediction::default(); services::MAX_TARGETS],
            outputs,
            metrics,
            history_frames: config.history_frames,
            evict_after: config.evict_after,
            max_streams: config.max_streams,
            features: config.features.or(predictor_needs_features.then(|| Duration::from_millis(100))),
            feature_states: Vec::with_capacity(services::MAX_TARGETS),
            predictor_scores: predictor_needs_features,
            run_ahead: config.run_ahead,
            ahead_due: None,
            rehearse: config.rehearse,
        };
        info!(namespace = %config.namespace, model = model.as_str(), wait = ?config.wait,
              zenoh = ?config.zenoh, "server ready");
        Ok(Self {
            config,
            subscriber,
            listener,
            engine,
            last_log: Instant::now(),
            _queryable: queryable,
            _session: session,
            node,
        })
    }

    /// A snapshot of the metrics, as the zenoh queryable answers it.
    pub fn metrics(&self) -> cogtraj_proto::metrics::MetricsReport {
        lock(&self.engine.metrics).report()
    }

    /// Serves frames on the calling thread (pinned to the configured frame-loop CPU, see
    /// [`crate::config::Pinning`]) until SIGINT or SIGTERM arrives or `shutdown` becomes true.
    ///
    /// # Errors
    /// [`ServerError`] when waiting or receiving fails for good.
    pub fn run(&mut self, shutdown: &AtomicBool) -> Result<(), ServerError> {
        if let Some(cpus) = self.config.cpus {
            match cogtraj_models::helper::pin_current_thread(cpus.frame_loop) {
                Ok(()) => info!(frame_loop = cpus.frame_loop, helpers = cpus.helpers, "threads pinned"),
                Err(error) => {
                    warn!(%error, cpu = cpus.frame_loop, "the frame loop could not be pinned; the OS places it")
                }
            }
        }
        match self.config.wait {
            WaitMode::Waitset => self.run_waitset(shutdown),
            WaitMode::BusyPoll => self.run_busy_poll(shutdown),
        }?;
        info!("server stopping");
        self.engine.log_summary();
        Ok(())
    }

    fn run_waitset(&mut self, shutdown: &AtomicBool) -> Result<(), ServerError> {
        let waitset = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| ServerError::Wait(format!("cannot create the WaitSet: {e:?}")))?;
        let guard = waitset
            .attach_notification(&self.listener)
            .map_err(|e| ServerError::Wait(format!("cannot attach the frame listener: {e:?}")))?;
        // Relaxed: the flag only asks the loop to stop; it orders no other memory.
        while !shutdown.load(Ordering::Relaxed) {
            let mut failure = None;
            // Wake for the work between frames when it falls due, if no frame comes first.
            let timeout =
                self.engine.next_work().map_or(TICK, |due| due.saturating_duration_since(Instant::now()).min(TICK));
            let result = waitset
                .wait_and_process_once_with_timeout(
                    |id| {
                        if id.has_event_from(&guard) {
                            // Consume the notifications; the frames themselves are drained below.
                            if let Err(e) = self.listener.try_wait(|_| {}) {
                                failure = Some(ServerError::Wait(format!("listener failed: {e:?}")));
                                return CallbackProgression::Stop;
                            }
                        }
                        CallbackProgression::Continue
                    },
                    timeout,
                )
                .map_err(|e| ServerError::Wait(format!("WaitSet failed: {e:?}")))?;
            if let Some(failure) = failure {
                return Err(failure);
            }
            // Drain also on a timeout: a frame whose notification was lost is still served.
            drain(&self.subscriber, &mut self.engine)?;
            self.engine.between_frames(&|| frames_waiting(&self.subscriber));
            self.engine.housekeeping(&mut self.last_log, self.config.log_interval);
            // Only SIGINT and SIGTERM stop the server; any other signal (SIGCONT after a
            // debugger's SIGSTOP, SIGCHLD, SIGWINCH) interrupts the wait, which simply resumes.
            if matches!(result, WaitSetRunResult::TerminationRequest) {
                break;
            }
        }
        Ok(())
    }

    fn run_busy_poll(&mut self, shutdown: &AtomicBool) -> Result<(), ServerError> {
        let mut last_check = Instant::now();
        loop {
            if drain(&self.subscriber, &mut self.engine)? == 0 {
                self.engine.between_frames(&|| frames_waiting(&self.subscriber));
                std::hint::spin_loop();
            }
            if last_check.elapsed() >= Duration::from_millis(1) {
                last_check = Instant::now();
                // Relaxed: see run_waitset. `node.wait(ZERO)` reports SIGINT / SIGTERM (other
                // signals come back as `Interrupt`, which is no reason to stop).
                let terminate = matches!(self.node.wait(Duration::ZERO), Err(NodeWaitFailure::TerminationRequest));
                if shutdown.load(Ordering::Relaxed) || terminate {
                    return Ok(());
                }
                self.engine.housekeeping(&mut self.last_log, self.config.log_interval);
            }
        }
    }
}

/// Whether a frame waits in the subscriber (a failed check counts as one: the next drain reports
/// the failure).
fn frames_waiting(subscriber: &Subscriber<ipc::Service, AgentFrame, ()>) -> bool {
    subscriber.has_samples().unwrap_or(true)
}

/// Serves every frame waiting in the subscriber; returns how many there were.
fn drain(subscriber: &Subscriber<ipc::Service, AgentFrame, ()>, engine: &mut Engine) -> Result<usize, ServerError> {
    let mut served = 0;
    loop {
        let sample = subscriber.receive().map_err(ClientError::ipc("receive a frame", "agents"))?;
        let Some(sample) = sample else {
            if let (true, Some(delay), None) = (served > 0, engine.run_ahead, engine.ahead_due) {
                engine.ahead_due = Some(Instant::now() + delay);
            }
            return Ok(served);
        };
        served += 1;
        engine.serve(sample.payload(), Instant::now());
    }
}

impl Engine {
    /// Drops silent streams and writes the periodic summary when `log_interval` has passed
    /// since `last_log`.
    fn housekeeping(&mut self, last_log: &mut Instant, log_interval: Option<Duration>) {
        let evict_after = self.evict_after;
        let before = self.streams.len();
        let predictor = &mut self.predictor;
        self.streams.retain(|id, stream| {
            let keep = stream.last_frame_at.elapsed() <= evict_after;
            if !keep {
                debug!(stream = id, "stream silent, dropping its scene");
                predictor.forget_stream(*id);
            }
            keep
        });
        if self.streams.len() != before {
            let agents = self.streams.values().map(|s| s.scene.len()).sum();
            let mut m = lock(&self.metrics);
            m.streams = self.streams.len();
            m.agents = agents;
        }
        if log_interval.is_some_and(|interval| last_log.elapsed() >= interval) {
            *last_log = Instant::now();
            self.log_summary();
        }
    }

    fn log_summary(&self) {
        let report = lock(&self.metrics).report();
        let c = report.counters;
        let e2e = report.stage("end_to_end");
        info!(
            received = c.frames_received,
            missed = c.frames_missed,
            answered = c.frames_answered,
            refused_frames = c.frames_over_capacity
                + c.frames_time_backwards
                + c.frames_clock_ahead
                + c.frames_bad_target_mode
                + c.frames_too_many_streams,
            streams_reset = c.streams_reset,
            dropped_agents = c.agents_non_finite + c.agents_duplicate_id + c.agents_unknown_kind,
            e2e_p50_us = e2e.map(|s| s.p50_us),
            e2e_p99_us = e2e.map(|s| s.p99_us),
            e2e_p999_us = e2e.map(|s| s.p999_us),
            "metrics"
        );
    }

    /// When the next work between frames falls due: the work run ahead, or the first rehearsal.
    fn next_work(&self) -> Option<Instant> {
        let rehearsals = self.rehearse.into_iter().flat_map(|lead| {
            self.streams.values().filter_map(move |s| s.rehearsal.due.map(|due| rehearsal_start(due, lead)))
        });
        self.ahead_due.into_iter().chain(rehearsals).min()
    }

    /// Between frames, for each stream whose next step frame is due within `rehearse`: its last
    /// step's features and windows computed again ([`rehearse_step`]: the same numbers into the
    /// same buffers), pass after pass until a frame waits or shortly before the expected arrival
    /// ([`rehearsal_end`]), so that the step's code is in the core's caches and branch predictors
    /// when the frame comes. Each spell is timed as [`Stage::Rehearsal`].
    fn rehearse(&mut self, frames_waiting: &dyn Fn() -> bool) {
        let Some(lead) = self.rehearse else { return };
        for (&stream_id, stream) in &mut self.streams {
            let (Some(due), Some(features)) = (stream.rehearsal.due, stream.features.as_mut()) else { continue };
            let start = Instant::now();
            if start < rehearsal_start(due, lead) {
                continue;
            }
            let until = rehearsal_end(due);
            // Whether a waiting frame cut the rehearsal short: it may be the step frame itself
            // (which sets the next due time), else the rehearsal resumes once it is served.
            let mut interrupted = frames_waiting();
            if start < until && !interrupted {
                enter(Some(Stage::Rehearsal));
                // No pass starts that would end past `until` at the last pass's length.
                let mut pass = Duration::ZERO;
                loop {
                    let began = Instant::now();
                    interrupted = frames_waiting();
                    if interrupted || began + pass >= until {
                        break;
                    }
                    let targets = &stream.rehearsal.targets;
                    rehearse_step(self.predictor.as_mut(), features, stream_id, &stream.scene, targets);
                    pass = began.elapsed();
                }
                enter(None);
                lock(&self.metrics).record(Stage::Rehearsal, start.elapsed());
            }
            if !interrupted {
                stream.rehearsal.due = None;
            }
        }
    }

    /// Between frames, once the work run ahead is due (`run_ahead` after a frame served, so
    /// that the planner takes its answers before the server's threads get busy again): the
    /// predictor's work for the next frames, a stream at a time until none is left or a frame
    /// waits (then it waits for that frame to be served), timed as [`Stage::Ahead`] when there
    /// was some.
    fn between_frames(&mut self, frames_waiting: &dyn Fn() -> bool) {
        self.rehearse(frames_waiting);
        if self.ahead_due.is_none_or(|due| Instant::now() < due) {
            return;
        }
        enter(Some(Stage::Ahead));
        let start = Instant::now();
        let mut worked = false;
        // Waiting frames go first; the frames served then set the next due time.
        while !frames_waiting() && self.predictor.prepare() {
            worked = true;
        }
        self.ahead_due = None;
        enter(None);
        if worked {
            lock(&self.metrics).record(Stage::Ahead, start.elapsed());
        }
    }

    /// Admits one frame, updates its stream's scene, predicts and publishes.
    fn serve(&mut self, frame: &AgentFrame, received_at: Instant) {
        enter(Some(Stage::Receive));
        self.serve_stages(frame, received_at);
        enter(None);
    }

    fn serve_stages(&mut self, frame: &AgentFrame, received_at: Instant) {
        let stream_count = self.streams.len();
        let mut stream = match self.streams.get_mut(&frame.stream_id) {
            Some(stream) => Some(stream),
            None if stream_count < self.max_streams => None,
            None => return self.refuse(frame, FrameRejection::TooManyStreams(self.max_streams), 0),
        };
        // A frame that reaches a 5 Hz step runs the step's measures on the shared helper: woken
        // now, the helper's wake-up overlaps with admission and the scene update.
        if stream.as_ref().and_then(|s| s.features.as_ref()).is_some_and(|f| f.reaches_step(frame.timestamp_ns)) {
            cogtraj_models::helper::wake_shared();
        }
        // Frames between this one and the stream's last one never arrived.
        let missed = stream.as_deref_mut().map_or(0, |s| {
            let gap = frame.sequence.saturating_sub(s.last_sequence.saturating_add(1));
            s.last_sequence = frame.sequence;
            gap
        });
        if missed > 0 {
            debug!(stream = frame.stream_id, sequence = frame.sequence, missed, "frames missed before this one");
        }
        let previous_ns = stream.as_ref().map(|s| s.last_timestamp_ns);
        let mut reset = false;
        let dropped = match self.admission.check(frame, previous_ns) {
            Ok(dropped) => dropped,
            Err(FrameRejection::TimeBackwards { .. })
                if stream.as_ref().is_some_and(|s| s.behind_in_a_row + 1 >= RESET_AFTER_BEHIND) =>
            {
                // The stream's time went back for good: start it afresh from this frame.
                warn!(stream = frame.stream_id, sequence = frame.sequence, "stream time went back; stream reset");
                self.predictor.forget_stream(frame.stream_id);
                self.streams.remove(&frame.stream_id);
                reset = true;
                match self.admission.check(frame, None) {
                    Ok(dropped) => dropped,
                    Err(rejection) => return self.refuse(frame, rejection, missed),
                }
            }
            Err(rejection) => {
                if let (Some(s), FrameRejection::TimeBackwards { .. }) =
                    (self.streams.get_mut(&frame.stream_id), &rejection)
                {
                    s.behind_in_a_row += 1;
                }
                return self.refuse(frame, rejection, missed);
            }
        };
        let history_frames = self.history_frames;
        let features = self.features;
        let stream = self.streams.entry(frame.stream_id).or_insert_with(|| Stream {
            scene: Scene::new(history_frames),
            last_timestamp_ns: 0,
            last_frame_at: received_at,
            // Each stream on its own phase of the 5 Hz grid, so the streams' network steps do
            // not all land on the same frame time (stream 0 keeps the plain grid).
            features: features.map(|period| {
                StreamFeatures::with_phase(nanos(period), StreamFeatures::phase_of_stream(frame.stream_id))
                    .with_capacity(cogtraj_proto::AGENT_CAPACITY)
            }),
            scores: HashMap::new(),
            last_sequence: frame.sequence,
            behind_in_a_row: 0,
            rehearsal: Rehearsal { due: None, targets: Vec::with_capacity(cogtraj_proto::AGENT_CAPACITY) },
        });
        stream.last_timestamp_ns = frame.timestamp_ns;
        stream.last_frame_at = received_at;
        stream.behind_in_a_row = 0;
        stream.scene.observe(frame.timestamp_ns, self.admission.agents());
        let evicted = stream.scene.evict_unseen(u64::try_from(self.evict_after.as_nanos()).unwrap_or(u64::MAX));
        if !dropped.is_empty() {
            debug!(stream = frame.stream_id, sequence = frame.sequence, ?dropped, "dropped part of a frame");
        }
        let t_received = Instant::now();
        enter(Some(Stage::Features));

        let stream_id = frame.stream_id;
        // A predictor that reads the features scores its targets from the same windows.
        let scores = (!self.predictor_scores).then_some(&mut stream.scores);
        let new_steps = match stream.features.as_mut() {
            Some(cache) => update_features(cache, scores, frame, &self.admission, &mut self.feature_states),
            None => 0,
        };
        let targets = self.admission.targets();
        let input = Frame {
            stream_id,
            scene: &stream.scene,
            targets,
            features: stream.features.as_ref().map(StreamFeatures::features),
            new_steps,
        };
        let features = self.predictor.update_features(&input);
        if new_steps > 0 && self.rehearse.is_some() {
            stream.rehearsal.due = Some(received_at + STEP);
            stream.rehearsal.targets.clear();
            stream.rehearsal.targets.extend_from_slice(targets);
        }
        let t_features = Instant::now();
        enter(Some(Stage::Inference));

        // The predictor writes straight into a loaned shared-memory sample; only when none can be
        // loaned does it write into the server's own buffer, which is then copied out. The loan is
        // publication work (timed with inference, marked as publish).
        enter(Some(Stage::Publish));
        let mut loan = self.outputs.loan(targets.len());
        enter(Some(Stage::Inference));
        let predictions = match &mut loan {
            Ok(loan) => loan.targets(),
            Err(_) => &mut self.predictions[..targets.len()],
        };
        let inference = features.and_then(|()| self.predictor.predict(&input, predictions));
        if inference.is_ok() && stream.features.is_some() && !self.predictor_scores {
            for (prediction, id) in predictions.iter_mut().zip(targets) {
                let (safety, behaviour) = stream.scores.get(id).copied().unwrap_or_default();
                (prediction.safety, prediction.behaviour) = (safety, behaviour);
            }
        }
        let t_inference = Instant::now();
        enter(Some(Stage::Publish));

        // (answered on shared memory, some transport failed)
        let (mut answered, mut publish_failed) = (false, false);
        if let Err(error) = inference {
            // Admission only passes targets that are in the scene, so this is a predictor bug.
            warn!(stream = stream_id, sequence = frame.sequence, %error, "prediction failed; frame not answered");
            publish_failed = true;
        } else {
            let header = PredictionHeader {
                stream_id,
                target_count: targets.len() as u32,
                sequence: frame.sequence,
                frame_timestamp_ns: frame.timestamp_ns,
                published_at_ns: now_ns(),
                model: self.model,
                timings: StageTimings {
                    receive_ns: nanos(t_received - received_at),
                    features_ns: nanos(t_features - t_received),
                    inference_ns: nanos(t_inference - t_features),
                },
            };
            let published = match loan {
                Ok(loan) => self.outputs.send(loan, &header),
                Err(error) => {
                    // The set still goes to zenoh; shared memory counts as failed.
                    let _ = self.outputs.publish_remote(&header, &self.predictions[..targets.len()]);
                    Err(error)
                }
            };
            match published {
                Ok(()) => answered = true,
                Err(error @ PublishError::ZenohBehind { .. }) => {
                    // Counted; logged quietly, since a slow remote side can cause it every frame.
                    debug!(stream = stream_id, sequence = frame.sequence, %error, "zenoh behind");
                    (answered, publish_failed) = (true, true);
                }
                Err(error) => {
                    warn!(stream = stream_id, sequence = frame.sequence, %error, "publishing failed");
                    answered = !matches!(error, PublishError::SharedMemory(_));
                    publish_failed = true;
                }
            }
        }
        let t_published = Instant::now();
        enter(None);
        let end_to_end_ns = now_ns().saturating_sub(frame.timestamp_ns);

        let agents = self.streams.values().map(|s| s.scene.len()).sum();
        let mut m = lock(&self.metrics);
        m.counters.frames_received += 1;
        m.counters.frames_missed += missed;
        m.counters.streams_reset += u64::from(reset);
        dropped.count(&mut m.counters);
        m.counters.agents_evicted += evicted as u64;
        m.counters.targets_fallback = self.predictor.fallbacks();
        m.counters.publish_failures += u64::from(publish_failed);
        m.counters.frames_answered += u64::from(answered);
        m.streams = self.streams.len();
        m.agents = agents;
        m.record(Stage::Receive, t_received - received_at);
        m.record(Stage::Features, t_features - t_received);
        m.record(Stage::Inference, t_inference - t_features);
        m.record(Stage::Publish, t_published - t_inference);
        m.record(Stage::EndToEnd, Duration::from_nanos(end_to_end_ns));
    }

    fn refuse(&mut self, frame: &AgentFrame, rejection: FrameRejection, missed: u64) {
        warn!(stream = frame.stream_id, sequence = frame.sequence, %rejection, "frame refused");
        let mut m = lock(&self.metrics);
        m.counters.frames_received += 1;
        m.counters.frames_missed += missed;
        rejection.count(&mut m.counters);
    }
}

/// Feeds the admitted agents of `frame` to the stream's feature cache and, when that completes a
/// 5 Hz step and `scores` is given, recomputes every target's scores; between steps the scores
/// of the last step stay. Returns the 5 Hz steps the frame completed.
fn update_features(
    cache: &mut StreamFeatures,
    scores: Option<&mut HashMap<u32, (SafetyScores, BehaviourScores)>>,
    frame: &AgentFrame,
    admission: &Admission,
    states: &mut Vec<(u32, State)>,
) -> usize {
    states.clear();
    states.extend(admission.agents().iter().map(|a| (a.id, State::from(a))));
    match cache.observe(frame.timestamp_ns, states) {
        Ok(0) => 0,
        Ok(steps) => {
            let Some(scores) = scores else { return steps };
            scores.clear();
            for &id in admission.targets() {
                if let Ok(window) = cache.features().window(id) {
                    scores.insert(id, target_scores(&window));
                }
            }
            steps
        }
        // Admission passed only finite states and frames moving forward in time.
        Err(error) => {
            warn!(stream = frame.stream_id, sequence = frame.sequence, %error, "feature update failed");
            0
        }
    }
}

fn nanos(d: Duration) -> u64 {
    u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)
}

/// Declares the metrics queryable: every query is answered with the current report as JSON.
fn declare_metrics(
    session: &zenoh::Session,
    namespace: &str,
    metrics: Arc<Mutex<Metrics>>,
) -> Result<zenoh::query::Queryable<()>, ServerError> {
    let key = names::metrics_key(namespace);
    let reply_key = key.clone();
    session
        .declare_queryable(key.clone())
        .callback(move |query| {
            let report = lock(&metrics).report();
            match serde_json::to_vec(&report) {
                Ok(json) => {
                    if let Err(error) = query.reply(reply_key.clone(), json).wait() {
                        debug!(%error, "metrics reply failed");
                    }
                }
                Err(error) => warn!(%error, "metrics report does not serialise"),
            }
        })
        .wait()
        .map_err(|source| ServerError::Zenoh { op: "declare the metrics queryable", key, source })
}
