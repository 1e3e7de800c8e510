//! The [`Predictor`] trait: what the server asks of a model each frame.

use cogtraj_proto::{ModelId, TargetPrediction};

use crate::Scene;
use crate::features::online::OnlineFeatures;
use crate::features::stream::StreamFeatures;

/// Why a predictor could not answer.
#[derive(Debug, thiserror::Error)]
pub enum PredictError {
    /// A target has no track in the scene.
    #[error("target {id} has no track in the scene of stream {stream_id}")]
    UnknownTarget {
        /// The stream asked about.
        stream_id: u32,
        /// The missing agent id.
        id: u32,
    },
    /// The output buffer does not have one slot per target.
    #[error("output holds {out} predictions for {targets} targets")]
    OutputLength {
        /// Targets asked for.
        targets: usize,
        /// Slots given.
        out: usize,
    },
}

/// One accepted frame of one stream, as the server hands it to a predictor.
#[derive(Clone, Copy)]
pub struct Frame<'a> {
    /// The stream.
    pub stream_id: u32,
    /// The stream's scene, already holding this frame.
    pub scene: &'a Scene,
    /// The agents to predict, in the order of the answer.
    pub targets: &'a [u32],
    /// The stream's 5 Hz cognitive features, when the server computes them.
    pub features: Option<&'a OnlineFeatures>,
    /// How many 5 Hz feature steps this frame completed (0 between steps).
    pub new_steps: usize,
}

impl<'a> Frame<'a> {
    /// A frame without features (what the physics baselines need).
    pub fn new(stream_id: u32, scene: &'a Scene, targets: &'a [u32]) -> Self {
        Frame { stream_id, scene, targets, features: None, new_steps: 0 }
    }
}

/// A trajectory predictor, called by the server once per accepted frame.
///
/// The server first calls [`Predictor::update_features`] with the frame (its scene already
/// holding the new states), then [`Predictor::predict`] for all targets of the frame in one
/// batch. A predictor may keep per-stream caches keyed by the stream id; it is told when a
/// stream's scene is dropped through [`Predictor::forget_stream`].
pub trait Predictor: Send {
    /// The id written into every prediction set this predictor produces.
    fn model_id(&self) -> ModelId;

    /// Whether the predictor reads [`Frame::features`]: the server then computes them, and the
    /// predictor fills each target's safety and behaviour scores from the same windows.
    fn needs_features(&self) -> bool {
        false
    }

    /// Brings per-target inputs up to date with the frame. Runs in the server's `features`
    /// stage; the default does nothing.
    ///
    /// # Errors
    /// A [`PredictError`] when the features cannot be computed.
    fn update_features(&mut self, frame: &Frame<'_>) -> Result<(), PredictError> {
        let _ = frame;
        Ok(())
    }

    /// Predicts every target, writing `out[i]` for `frame.targets[i]`. Runs in the server's
    /// `inference` stage.
    ///
    /// The slots are reused from frame to frame and hold an earlier prediction: start each with
    /// [`TargetPrediction::reset`] and then write its modes, so no stale mode survives.
    ///
    /// # Errors
    /// [`PredictError::OutputLength`] when `out` and the targets differ in length,
    /// [`PredictError::UnknownTarget`] when a target has no track.
    fn predict(&mut self, frame: &Frame<'_>, out: &mut [TargetPrediction]) -> Result<(), PredictError>;

    /// The features stage's work for `frame`, the last frame served, again, changing no answer:
    /// what a server runs just before a frame that it expects to complete a 5 Hz step, so that
    /// the step's code is in the core's caches when the frame comes (see
    /// [`crate::features::online::OnlineFeatures::rehearse`]). The default does nothing.
    fn rehearse(&mut self, frame: &Frame<'_>) {
        let _ = frame;
    }

    /// Work for frames still to come that needs nothing from them: the cognitive model on the
    /// engine runs its next 5 Hz step's recurrences ahead ([`crate::engine::Engine::prepare`]).
    /// Each call does one stream's share and returns whether there was any (the default: none);
    /// the server calls it again while it returns `true` and no frame waits, outside every
    /// frame's stages (a frame that arrives during one call waits for that call).
    fn prepare(&mut self) -> bool {
        false
    }

    /// Targets answered so far by a simpler model than this one (the default: none).
    fn fallbacks(&self) -> u64 {
        0
    }

    /// Drops any cache kept for a stream that no longer exists. The default does nothing.
    fn forget_stream(&mut self, stream_id: u32) {
        let _ = stream_id;
    }
}

/// One pass of rehearsing a stream's last 5 Hz step, as a server runs it before the stream's next
/// step frame: the step's features again ([`StreamFeatures::rehearse`]), then the predictor's
/// work on them for the last frame's `targets` ([`Predictor::rehearse`]). The same numbers into
/// the same buffers: no answer changes.
pub fn rehearse_step(
    predictor: &mut dyn Predictor,
    features: &mut StreamFeatures,
    stream_id: u32,
    scene: &Scene,
    targets: &[u32],
) {
    features.rehearse();
    let last = Frame { stream_id, scene, targets, features: Some(features.features()), new_steps: 0 };
    predictor.rehearse(&last);
}
