//! What the server answers: a [`PredictionHeader`] and one [`TargetPrediction`] per target.
//!
//! In shared memory the header is the iceoryx2 user header and the targets are the slice payload;
//! over zenoh both travel as one [`PredictionSet`] (see [`crate::codec`]).

use iceoryx2::prelude::ZeroCopySend;
use serde::{Deserialize, Serialize};

/// Predicted future steps per mode: 25 steps at 5 Hz, i.e. 5 s.
pub const FUTURE_STEPS: usize = 25;

/// Time between two predicted steps, seconds (5 Hz).
pub const STEP_SECONDS: f32 = 0.2;

/// Most modes one target can carry: the cognitive model's 3 lateral x 3 longitudinal maneuvers.
pub const MAX_MODES: usize = 9;

/// Which predictor produced a prediction set: a short ASCII name, zero-padded to 32 bytes.
#[derive(Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::ModelId/v1")]
#[repr(C)]
pub struct ModelId(pub [u8; 32]);

impl ModelId {
    /// A model id from a name; names longer than 32 bytes are cut at a character boundary.
    pub fn new(name: &str) -> Self {
        let mut bytes = [0u8; 32];
        let mut end = name.len().min(32);
        while !name.is_char_boundary(end) {
            end -= 1;
        }
        bytes[..end].copy_from_slice(&name.as_bytes()[..end]);
        Self(bytes)
    }

    /// The name, without padding; `"?"` when the bytes are not UTF-8.
    pub fn as_str(&self) -> &str {
        let end = self.0.iter().position(|&b| b == 0).unwrap_or(32);
        std::str::from_utf8(&self.0[..end]).unwrap_or("?")
    }
}

impl std::fmt::Debug for ModelId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ModelId({:?})", self.as_str())
    }
}

/// Time the server spent on one frame, per stage, nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::StageTimings/v1")]
#[repr(C)]
pub struct StageTimings {
    /// From taking the frame out of shared memory to the updated scene (validation, history).
    pub receive_ns: u64,
    /// Feature update for the frame's agents.
    pub features_ns: u64,
    /// Batched inference over the frame's targets.
    pub inference_ns: u64,
}

/// Header of a prediction set: which frame it answers, by which model, at what cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::PredictionHeader/v1")]
#[repr(C)]
pub struct PredictionHeader {
    /// Stream id of the answered frame.
    pub stream_id: u32,
    /// How many [`TargetPrediction`]s follow.
    pub target_count: u32,
    /// Sequence number of the answered frame.
    pub sequence: u64,
    /// Timestamp of the answered frame, nanoseconds since the UNIX epoch.
    pub frame_timestamp_ns: u64,
    /// When inference ended and publication began, nanoseconds since the UNIX epoch (the
    /// set is stamped before it is copied to shared memory and encoded for zenoh).
    pub published_at_ns: u64,
    /// The predictor that produced the set.
    pub model: ModelId,
    /// The server's stage timings for this frame.
    pub timings: StageTimings,
}

/// One predicted step of one mode: a bivariate Gaussian over the road-aligned position.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::GaussianStep/v1")]
#[repr(C)]
pub struct GaussianStep {
    /// Mean longitudinal position, metres, in the frame's road coordinates.
    pub mu_s: f32,
    /// Mean lateral position, metres.
    pub mu_d: f32,
    /// Standard deviation along the road, metres.
    pub sigma_s: f32,
    /// Standard deviation across the road, metres.
    pub sigma_d: f32,
    /// Correlation of the two, in (-1, 1).
    pub rho: f32,
}

/// The target's perceived-safety scores at the current step (zero until a model provides them).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::SafetyScores/v1")]
#[repr(C)]
pub struct SafetyScores {
    /// Largest inverse time to collision against any neighbour, 1/s (0: no closing neighbour).
    pub inverse_ttc: f32,
    /// Time exposed to a TTC below the threshold over the history window, seconds.
    pub tet_s: f32,
    /// Time-integrated TTC deficit over the history window, seconds squared.
    pub tit_s2: f32,
    /// Risk tendency index, dimensionless in [0, 1].
    pub rti: f32,
}

/// The target's driver-behaviour indices at the current step (zero until a model provides them).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::BehaviourScores/v1")]
#[repr(C)]
pub struct BehaviourScores {
    /// Behaviour magnitude index: size of the centralities.
    pub bmi: f32,
    /// Behaviour tendency index: their rate of change, per second.
    pub bti: f32,
    /// Behaviour curvature index: their second rate of change, per second squared.
    pub bci: f32,
}

/// The multimodal prediction of one target: `mode_count` modes of [`FUTURE_STEPS`] Gaussians.
///
/// 4,572 bytes, `#[repr(C)]`. Modes at index `mode_count` and above are zero.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, Serialize, Deserialize)]
#[type_name("cogtraj::TargetPrediction/v1")]
#[repr(C)]
pub struct TargetPrediction {
    /// The predicted agent.
    pub agent_id: u32,
    /// How many modes are valid, 1..=[`MAX_MODES`].
    pub mode_count: u32,
    /// Probability of each valid mode; they sum to 1.
    pub probabilities: [f32; MAX_MODES],
    /// `[mode][step]`: step `k` is `(k + 1) * 0.2 s` after the frame's timestamp.
    pub modes: [[GaussianStep; FUTURE_STEPS]; MAX_MODES],
    /// Perceived-safety scores of the target now.
    pub safety: SafetyScores,
    /// Driver-behaviour indices of the target now.
    pub behaviour: BehaviourScores,
}

impl Default for TargetPrediction {
    fn default() -> Self {
        Self {
            agent_id: 0,
            mode_count: 0,
            probabilities: [0.0; MAX_MODES],
            modes: [[GaussianStep::default(); FUTURE_STEPS]; MAX_MODES],
            safety: SafetyScores::default(),
            behaviour: BehaviourScores::default(),
        }
    }
}

impl TargetPrediction {
    /// Readies a reused slot for a new target with `mode_count` modes: sets the id and count,
    /// clears the probabilities and scores, and zeroes the modes the previous occupant used beyond
    /// `mode_count`. Modes below `mode_count` are left for the caller to overwrite.
    ///
    /// This keeps "modes at `mode_count` and above are zero" true without clearing all
    /// 4.5 KB of a slot for every target of every frame.
    pub fn reset(&mut self, agent_id: u32, mode_count: u32) {
        let previous = (self.mode_count as usize).min(MAX_MODES);
        let keep = (mode_count as usize).min(MAX_MODES);
        if previous > keep {
            self.modes[keep..previous].fill([GaussianStep::default(); FUTURE_STEPS]);
        }
        self.agent_id = agent_id;
        self.mode_count = mode_count;
        self.probabilities = [0.0; MAX_MODES];
        self.safety = SafetyScores::default();
        self.behaviour = BehaviourScores::default();
    }

    /// The valid modes, each with its probability; empty when `mode_count` is out of range.
    pub fn modes(&self) -> impl Iterator<Item = (f32, &[GaussianStep; FUTURE_STEPS])> {
        let count = if (1..=MAX_MODES as u32).contains(&self.mode_count) { self.mode_count as usize } else { 0 };
        self.probabilities[..count].iter().copied().zip(&self.modes[..count])
    }

    /// The mode with the highest probability, if any mode is valid.
    pub fn most_likely(&self) -> Option<&[GaussianStep; FUTURE_STEPS]> {
        self.modes().max_by(|a, b| a.0.total_cmp(&b.0)).map(|(_, steps)| steps)
    }
}

/// A whole prediction set as an owned value: the remote (zenoh) form after decoding.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
pub struct PredictionSet {
    /// Which frame, which model, what cost.
    pub header: PredictionHeader,
    /// One entry per target, in the order the frame listed them.
    pub targets: Vec<TargetPrediction>,
}

/// A prediction set borrowed from the server's buffers: what the encoder writes, with the same
/// wire layout as [`PredictionSet`], so the server never copies targets to send them remotely.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct PredictionSetView<'a> {
    /// Which frame, which model, what cost.
    pub header: &'a PredictionHeader,
    /// One entry per target.
    pub targets: &'a [TargetPrediction],
}

impl PredictionSet {
    /// A view of this set for encoding.
    pub fn view(&self) -> PredictionSetView<'_> {
        PredictionSetView { header: &self.header, targets: &self.targets }
    }
}
