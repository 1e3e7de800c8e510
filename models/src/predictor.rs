//! The [`Predictor`] trait: what the server asks of a model each frame.

use cogtraj_proto::{ModelId, TargetPrediction};

use crate::Scene;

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

/// A trajectory predictor, called by the server once per accepted frame.
///
/// The server first calls [`Predictor::update_features`] with the stream's scene (already holding
/// the new frame), then [`Predictor::predict`] for all targets of the frame in one batch. A
/// predictor may keep per-stream caches keyed by the stream id; it is told when a stream's scene
/// is dropped through [`Predictor::forget_stream`].
pub trait Predictor: Send {
    /// The id written into every prediction set this predictor produces.
    fn model_id(&self) -> ModelId;

    /// Brings per-agent features up to date with the newest frame of `scene`. Runs in the server's
    /// `features` stage; the default does nothing.
    ///
    /// # Errors
    /// A [`PredictError`] when the features cannot be computed.
    fn update_features(&mut self, stream_id: u32, scene: &Scene) -> Result<(), PredictError> {
        let _ = (stream_id, scene);
        Ok(())
    }

    /// Predicts every target, writing `out[i]` for `targets[i]`. Runs in the server's `inference`
    /// stage.
    ///
    /// The slots are reused from frame to frame and hold an earlier prediction: start each with
    /// [`TargetPrediction::reset`] and then write its modes, so no stale mode survives.
    ///
    /// # Errors
    /// [`PredictError::OutputLength`] when `out` and `targets` differ in length,
    /// [`PredictError::UnknownTarget`] when a target has no track.
    fn predict(
        &mut self,
        stream_id: u32,
        scene: &Scene,
        targets: &[u32],
        out: &mut [TargetPrediction],
    ) -> Result<(), PredictError>;

    /// Drops any cache kept for a stream that no longer exists. The default does nothing.
    fn forget_stream(&mut self, stream_id: u32) {
        let _ = stream_id;
    }
}
