//! [`CognitivePredictor`]: the cognitive network behind the [`Predictor`] trait, on the
//! inference engine (f32 or int8) or on burn (the f32 reference).
//!
//! The network reads the 5 Hz feature windows, which change only when a frame completes a 5 Hz
//! step. So the network runs once per step, for every target of that frame in one batch (on the
//! engine, with each stream's past-step input projections cached, [`ProjectionCache`], and the
//! windows read in place from the feature cache, [`SlotWindows`]), and
//! its answer is kept per target as offsets from the target's position at the step. Frames in
//! between (10 Hz perception gives one in two; 100 Hz gives nine in ten) are answered from that
//! answer, re-anchored to the target's state in the frame itself: with the decoder's own form
//! `mu(t) = v t + r(t) t`, each mode's learned deviation `r(t) t`, its spreads and the mode
//! probabilities are kept, and the constant-velocity part is redone from the frame's position
//! and velocity. At a step frame this is exactly the network's output. An answer older than
//! [`MAX_REANCHOR_NS`] is not re-anchored; a target without one (it appeared since the last
//! step, or its window cannot be built) is answered by constant velocity, and both are counted
//! ([`Predictor::fallbacks`], the server's `targets_fallback` counter).

use std::collections::HashMap;
use std::path::Path;

use burn::tensor::Device;
use cogtraj_proto::{BehaviourScores, FUTURE_STEPS, ModelId, STEP_SECONDS, SafetyScores, TargetPrediction};

use crate::data::windows::FUTURE;
use crate::engine::{Engine, EngineError, Precision, ProjectionCache};
use crate::features::online::OnlineFeatures;
use crate::features::scores::slot_scores;
use crate::features::stream::STEP_NS;
use crate::net::input::{Batch, InputScale, Sample};
use crate::net::window::{SlotWindow, SlotWindows};
use crate::net::{Network, to_predictions};
use crate::{Extrapolation, Frame, PredictError, Predictor, weights};

/// The oldest network answer re-anchored to a newer frame: two 5 Hz steps, nanoseconds.
pub const MAX_REANCHOR_NS: u64 = 2 * STEP_NS;

/// Targets per half below which a frame's windows are built on one thread: below it, waking the
/// helper costs more than half the work (about 5 us per window at 100 agents).
pub const MIN_TARGETS_PER_HALF: usize = 8;

/// Windows a thread takes at a time when two build a frame's windows.
const WINDOWS_PER_TAKE: usize = 4;

/// Builds the window of each of `targets` into `windows` (the same index), with its scores in
/// `built` (left `None` when the target's window cannot be built).
fn build_windows(
    features: &OnlineFeatures,
    targets: &[u32],
    windows: &mut [SlotWindow],
    built: &mut [Option<(SafetyScores, BehaviourScores)>],
) {
    for ((&id, window), built) in targets.iter().zip(windows).zip(built) {
        if window.fill(features, id).is_ok() {
            *built = Some(slot_scores(window.slots(), features));
        }
    }
}

/// Which implementation runs the network.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// [`crate::engine`]: f32 or int8, per-agent work shared, no padding.
    Engine,
    /// burn's flex backend, f32: the reference the engine is tested against.
    Burn,
}

// One predictor lives per server, so the variants' size difference costs nothing.
#[allow(clippy::large_enum_variant)]
enum Runner {
    Engine(Box<Engine>),
    Burn { network: Network, scale: InputScale, device: Device },
}

/// The network's last answer for one target.
struct Answer {
    /// Offsets from the target's position at the step, metres.
    prediction: TargetPrediction,
    /// The target's velocity at the step, m/s.
    velocity: [f32; 2],
    /// Frame time of the step, nanoseconds.
    at_ns: u64,
}

/// The cognitive model as a server predictor.
pub struct CognitivePredictor {
    runner: Runner,
    model: ModelId,
    answers: HashMap<u32, HashMap<u32, Answer>>,
    /// Per stream, the engine's input projections of past steps.
    projections: HashMap<u32, ProjectionCache>,
    /// The frame's network inputs are `windows[..ids.len()]` (and, for burn, the same as
    /// `samples[..ids.len()]`); the rest keep their buffers for later frames.
    windows: Vec<SlotWindow>,
    samples: Vec<Sample>,
    /// The target of each of the frame's windows.
    ids: Vec<u32>,
    /// Each window's target scores.
    scores: Vec<(SafetyScores, BehaviourScores)>,
    /// Per target of the frame: its scores when its window was built.
    built: Vec<Option<(SafetyScores, BehaviourScores)>>,
    fresh: Vec<TargetPrediction>,
    /// Whether `windows` waits for the network (built in the features stage of this frame).
    pending: bool,
    fallback: Extrapolation,
    fallbacks: u64,
}

impl CognitivePredictor {
    /// Loads the weights in `dir` for `backend` in `precision` (burn runs f32 only).
    ///
    /// # Errors
    /// [`EngineError`] naming the file and the problem; [`EngineError::Unsupported`] for burn
    /// with int8.
    pub fn load(dir: &Path, backend: Backend, precision: Precision) -> Result<Self, EngineError> {
        let runner = match backend {
            Backend::Engine => Runner::Engine(Box::new(Engine::load(dir, precision)?)),
            Backend::Burn if precision == Precision::Int8 => {
                return Err(EngineError::Unsupported {
                    path: dir.to_path_buf(),
                    problem: "the burn backend runs f32 only (its int8 path dequantises to f32)".into(),
                });
            }
            Backend::Burn => {
                let device = Device::flex();
                let (network, card) = weights::load(dir, &device)?;
                Runner::Burn { network, scale: card.scale, device }
            }
        };
        let backend_name = match backend {
            Backend::Engine => "engine",
            Backend::Burn => "burn",
        };
        Ok(CognitivePredictor {
            runner,
            model: ModelId::new(&format!("cognitive/{backend_name}-{}", precision.name())),
            answers: HashMap::new(),
            projections: HashMap::new(),
            windows: Vec::new(),
            samples: Vec::new(),
            ids: Vec::new(),
            scores: Vec::new(),
            built: Vec::new(),
            fresh: Vec::new(),
            pending: false,
            fallback: Extrapolation::constant_velocity(),
            fallbacks: 0,
        })
    }

    /// Splits the engine's frames over `threads` threads (see [`Engine::with_threads`]); the
    /// burn backend uses its own pool.
    pub fn with_threads(mut self, threads: usize) -> Self {
        if let Runner::Engine(engine) = &mut self.runner {
            engine.set_threads(threads);
        }
        self
    }

    /// Every target's window and scores (`windows[i]` and `built[i]` for `targets[i]`), the
    /// targets shared with the process's shared helper thread when there are
    /// [`MIN_TARGETS_PER_HALF`] or more per half.
    fn build_windows(&mut self, features: &OnlineFeatures, targets: &[u32]) {
        let n = targets.len();
        if self.windows.len() < n {
            self.windows.resize_with(n, SlotWindow::default);
        }
        self.built.clear();
        self.built.resize(n, None);
        // Both threads take the next few targets until none is left, so a helper that wakes
        // late (10 to 100 us on a virtual machine) or a half with larger windows delays nothing.
        let chunks = targets.chunks(WINDOWS_PER_TAKE).zip(self.windows[..n].chunks_mut(WINDOWS_PER_TAKE));
        let next = std::sync::Mutex::new(chunks.zip(self.built.chunks_mut(WINDOWS_PER_TAKE)));
        let build = || loop {
            let taken = next.lock().unwrap_or_else(std::sync::PoisonError::into_inner).next();
            let Some(((targets, windows), built)) = taken else { break };
            build_windows(features, targets, windows, built);
        };
        crate::helper::join_shared(n / 2 >= MIN_TARGETS_PER_HALF, build, build);
    }

    /// The network on the frame's windows, read from `features` (the cache they were built
    /// from, unchanged since).
    fn run_network(&mut self, stream_id: u32, features: &OnlineFeatures) {
        let n = self.ids.len();
        if self.fresh.len() < n {
            self.fresh.resize(n, TargetPrediction::default());
        }
        match &mut self.runner {
            Runner::Engine(engine) => {
                let cache = self.projections.entry(stream_id).or_default();
                let windows = SlotWindows { windows: &self.windows[..n], features };
                engine.forward_cached(cache, &windows, &self.ids, &mut self.fresh[..n]);
            }
            Runner::Burn { network, scale, device } => {
                let refs: Vec<&Sample> = self.samples[..n].iter().collect();
                let output = network.forward(&Batch::new(&refs, scale, device));
                let predictions = to_predictions(&output, &vec![[0.0; 2]; n], &self.ids);
                self.fresh[..n].copy_from_slice(&predictions);
            }
        }
    }
}

impl Predictor for CognitivePredictor {
    fn model_id(&self) -> ModelId {
        self.model
    }

    fn needs_features(&self) -> bool {
        true
    }

    /// At a frame that completed a 5 Hz step: the window of every target, the targets shared
    /// with the process's shared helper thread when there are [`MIN_TARGETS_PER_HALF`] or more
    /// per half (each target's window goes to its own [`SlotWindow`], which the engine reads in
    /// place at inference; the same windows either way).
    fn update_features(&mut self, frame: &Frame<'_>) -> Result<(), PredictError> {
        self.pending = false;
        let Some(features) = frame.features.filter(|_| frame.new_steps > 0) else { return Ok(()) };
        let n = frame.targets.len();
        let burn = matches!(self.runner, Runner::Burn { .. });
        if burn && self.samples.len() < n {
            self.samples.resize_with(n, Sample::default);
        }
        self.build_windows(features, frame.targets);
        // The burn backend reads samples: the windows copied (the reference, not the fast path).
        if burn {
            let windows = self.windows[..n].iter().zip(&mut self.samples[..n]).zip(&self.built).zip(frame.targets);
            for (((window, sample), built), &id) in windows {
                if built.is_some() {
                    sample.fill_from_slots(window.slots(), features, &features.history(id), &[None; FUTURE], 0);
                }
            }
        }
        // The targets whose window was built, in frame order, their windows moved to the front.
        self.ids.clear();
        self.scores.clear();
        for (i, &id) in frame.targets.iter().enumerate() {
            if let Some(scores) = self.built[i] {
                self.windows.swap(self.ids.len(), i);
                if burn {
                    self.samples.swap(self.ids.len(), i);
                }
                self.ids.push(id);
                self.scores.push(scores);
            }
        }
        self.pending = true;
        Ok(())
    }

    fn predict(&mut self, frame: &Frame<'_>, out: &mut [TargetPrediction]) -> Result<(), PredictError> {
        if frame.targets.len() != out.len() {
            return Err(PredictError::OutputLength { targets: frame.targets.len(), out: out.len() });
        }
        let now_ns = frame.scene.latest_ns().unwrap_or(0);
        if self.pending {
            self.pending = false;
            // The windows were built from this frame's features in its features stage.
            let features = frame.features.filter(|_| !self.ids.is_empty());
            if let Some(features) = features {
                self.run_network(frame.stream_id, features);
            }
            let answers = self.answers.entry(frame.stream_id).or_default();
            answers.clear();
            let built = if features.is_some() { self.ids.len() } else { 0 };
            let fresh = self.windows[..built].iter().zip(&self.ids).zip(&mut self.fresh).zip(&self.scores);
            for (((window, &id), prediction), &(safety, behaviour)) in fresh {
                (prediction.safety, prediction.behaviour) = (safety, behaviour);
                answers.insert(id, Answer { prediction: *prediction, velocity: window.velocity(), at_ns: now_ns });
            }
        }
        let answers = self.answers.get(&frame.stream_id);
        for (&id, slot) in frame.targets.iter().zip(out.iter_mut()) {
            let track = frame.scene.track(id).ok_or(PredictError::UnknownTarget { stream_id: frame.stream_id, id })?;
            let state = &track.latest().state;
            let answer = answers.and_then(|a| a.get(&id)).filter(|a| now_ns.saturating_sub(a.at_ns) <= MAX_REANCHOR_NS);
            let Some(answer) = answer else {
                self.fallbacks += 1;
                self.fallback.predict_state(id, state, None, slot);
                continue;
            };
            *slot = answer.prediction;
            let dv = [state.v_s - answer.velocity[0], state.v_d - answer.velocity[1]];
            for mode in &mut slot.modes[..answer.prediction.mode_count as usize] {
                for (k, step) in mode.iter_mut().enumerate().take(FUTURE_STEPS) {
                    let t = (k + 1) as f32 * STEP_SECONDS;
                    step.mu_s += state.s + dv[0] * t;
                    step.mu_d += state.d + dv[1] * t;
                }
            }
        }
        Ok(())
    }

    /// The frame's windows built again into the kept buffers, unless a network run still waits
    /// for them: between steps nothing reads them (the next step builds its own).
    fn rehearse(&mut self, frame: &Frame<'_>) {
        if let (false, Some(features)) = (self.pending, frame.features) {
            self.build_windows(features, frame.targets);
        }
    }

    /// On the engine: the next step's recurrences of one stream not yet prepared, run ahead
    /// (see [`Engine::prepare`]).
    fn prepare(&mut self) -> bool {
        let Runner::Engine(engine) = &mut self.runner else { return false };
        self.projections.values_mut().any(|cache| engine.prepare(cache))
    }

    /// Targets answered by constant velocity so far (no network answer, or one too old).
    fn fallbacks(&self) -> u64 {
        self.fallbacks
    }

    fn forget_stream(&mut self, stream_id: u32) {
        self.answers.remove(&stream_id);
        self.projections.remove(&stream_id);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scene;
    use crate::data::State;
    use crate::features::online::OnlineFeatures;
    use cogtraj_proto::{AgentKind, AgentState};

    fn shipped() -> std::path::PathBuf {
        cogtraj_proto::package_dir!().join("weights/cognitive")
    }

    /// Six cars on three lanes at 20 to 25 m/s, at time `t` seconds, shifted by `ds` metres and
    /// `dv` m/s.
    fn cars(t: f32, ds: f32, dv: f32) -> Vec<AgentState> {
        (0..6u32)
            .map(|i| {
                let v = 20.0 + i as f32;
                AgentState::new(i + 1, AgentKind::Human)
                    .with_position(15.0 * i as f32 + v * t + ds, 3.66 * (i % 3) as f32)
                    .with_velocity(v + dv, 0.0)
                    .with_lane((i % 3) as i32)
            })
            .collect()
    }

    /// At a step frame the answer is the network's (offsets from the target's position); a frame
    /// 0.1 s later, with the target 2 m further and 1 m/s faster than the step said, moves every
    /// mean by 2 m + 1 m/s times the horizon and keeps spreads and probabilities; a target the
    /// features do not know, and an answer older than 0.4 s, fall back to constant velocity and
    /// are counted.
    #[test]
    fn frames_between_steps_reanchor_the_last_answer_and_fallbacks_are_counted() {
        let mut predictor = CognitivePredictor::load(&shipped(), Backend::Engine, Precision::F32).unwrap();
        let (mut scene, mut online) = (Scene::new(32), OnlineFeatures::new());
        let step_ns = |k: i64| k as u64 * STEP_NS;
        for k in 0..20i64 {
            let states = cars(k as f32 * 0.2, 0.0, 0.0);
            scene.observe(step_ns(k), &states);
            let frame: Vec<(u32, State)> = states.iter().map(|a| (a.id, State::from(a))).collect();
            online.observe(k, &frame).unwrap();
        }
        fn frame<'a>(scene: &'a Scene, targets: &'a [u32], online: &'a OnlineFeatures, new_steps: usize) -> Frame<'a> {
            Frame { stream_id: 0, scene, targets, features: Some(online), new_steps }
        }
        let mut out = [TargetPrediction::default()];
        predictor.update_features(&frame(&scene, &[3], &online, 1)).unwrap();
        predictor.predict(&frame(&scene, &[3], &online, 1), &mut out).unwrap();
        assert_eq!((out[0].mode_count, predictor.fallbacks()), (9, 0));
        let target = scene.track(3).unwrap().latest().state;
        let mut engine = Engine::load(&shipped(), Precision::F32).unwrap();
        let sample = Sample::new(&online.window(3).unwrap(), &online.history(3), &[None; FUTURE], 0);
        let mut direct = [TargetPrediction::default()];
        engine.forward(&[&sample], &[3], &mut direct);
        for (a, b) in out[0].modes.iter().flatten().zip(direct[0].modes.iter().flatten()).take(9 * FUTURE_STEPS) {
            assert!((a.mu_s - target.s - b.mu_s).abs() < 1e-3 && (a.sigma_d - b.sigma_d).abs() < 1e-6);
        }

        let t = 19.0 * 0.2 + 0.1;
        scene.observe(step_ns(19) + STEP_NS / 2, &cars(t, 0.5, 1.0));
        let mut later = [TargetPrediction::default()];
        predictor.update_features(&frame(&scene, &[3], &online, 0)).unwrap();
        predictor.predict(&frame(&scene, &[3], &online, 0), &mut later).unwrap();
        let now = scene.track(3).unwrap().latest().state;
        for (k, (a, b)) in later[0].modes[0].iter().zip(&out[0].modes[0]).enumerate() {
            let horizon = (k + 1) as f32 * STEP_SECONDS;
            let expected = (now.s - target.s) + (now.v_s - target.v_s) * horizon;
            assert!((a.mu_s - b.mu_s - expected).abs() < 1e-3, "step {k}: {} against {expected}", a.mu_s - b.mu_s);
            assert_eq!((a.sigma_s, a.rho), (b.sigma_s, b.rho));
        }
        assert_eq!(later[0].probabilities, out[0].probabilities);

        scene.observe(step_ns(19) + STEP_NS / 2 + 1, &[AgentState::new(99, AgentKind::Human).with_velocity(20.0, 0.0)]);
        predictor.predict(&frame(&scene, &[99], &online, 0), &mut later).unwrap();
        assert_eq!((later[0].mode_count, predictor.fallbacks()), (1, 1));

        scene.observe(step_ns(22), &cars(22.0 * 0.2, 0.0, 0.0));
        predictor.predict(&frame(&scene, &[3], &online, 0), &mut out).unwrap();
        assert_eq!((out[0].mode_count, predictor.fallbacks()), (1, 2), "an answer 0.6 s old is not re-anchored");
    }

    /// A predictor that runs each next step's recurrences ahead between frames (as the server
    /// does) answers every frame as one that does not, bit for bit, at step frames and between
    /// them, and says when it had work to run ahead, one stream per call.
    #[test]
    fn running_ahead_and_rehearsing_between_frames_change_no_answer() {
        let load = || CognitivePredictor::load(&shipped(), Backend::Engine, Precision::Int8).unwrap();
        let (mut ahead, mut plain) = (load(), load());
        let (mut scene, mut online) = (Scene::new(32), OnlineFeatures::new());
        let targets = [1, 2, 3, 4, 5, 6];
        let (mut prepared, mut compared) = (0, 0);
        // 10 Hz frames: every other one completes a 5 Hz step.
        for k in 0..60i64 {
            let states = cars(k as f32 * 0.1, 0.0, 0.0);
            scene.observe(k as u64 * STEP_NS / 2, &states);
            let new_steps = usize::from(k % 2 == 0);
            if new_steps == 1 {
                let frame: Vec<(u32, State)> = states.iter().map(|a| (a.id, State::from(a))).collect();
                online.observe(k / 2, &frame).unwrap();
            }
            let frame = Frame { stream_id: 0, scene: &scene, targets: &targets, features: Some(&online), new_steps };
            let (mut want, mut got) = ([TargetPrediction::default(); 6], [TargetPrediction::default(); 6]);
            for (predictor, out) in [(&mut plain, &mut want), (&mut ahead, &mut got)] {
                predictor.update_features(&frame).unwrap();
                predictor.predict(&frame, out).unwrap();
            }
            assert!(want == got, "frame {k}: the answers differ");
            compared += usize::from(want[0].mode_count == 9);
            prepared += usize::from(ahead.prepare());
            assert!(!ahead.prepare(), "frame {k}: prepared twice");
            // As a server before the next step frame: the last frame's windows built again.
            ahead.rehearse(&frame);
            ahead.rehearse(&frame);
        }
        assert!(compared > 40, "{compared} frames answered by the network");
        assert!(prepared >= 20, "{prepared} preparations");
        // Two streams at one step: a call prepares one of them, the next the other, then none.
        let mut out = [TargetPrediction::default(); 6];
        for stream_id in [0, 1] {
            let frame = Frame { stream_id, scene: &scene, targets: &targets, features: Some(&online), new_steps: 1 };
            ahead.update_features(&frame).unwrap();
            ahead.predict(&frame, &mut out).unwrap();
        }
        assert_eq!([ahead.prepare(), ahead.prepare(), ahead.prepare()], [true, true, false]);
    }
}
