//! What a training run is asked to do and what each epoch reports: plain settings, recorded in
//! every model card, so they exist without the training code (the server reads cards too).

use serde::{Deserialize, Serialize};

/// Training settings; every field has the default the shipped model used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Passes over the training windows.
    pub epochs: usize,
    /// Epochs of MSE-only warm-up before the Kendall objective.
    pub warmup_epochs: usize,
    /// Windows per batch.
    pub batch_size: usize,
    /// Learning rate at each restart.
    pub learning_rate: f64,
    /// Learning rate at the end of each cosine period.
    pub min_learning_rate: f64,
    /// Epochs per cosine period.
    pub restart_epochs: usize,
    /// Largest L2 norm of each parameter's gradient.
    pub gradient_clip: f32,
    /// Seed of the initial weights, the window choice and the batch order.
    pub seed: u64,
    /// Training windows used (drawn at random); 0: all of them.
    pub train_windows: usize,
    /// Validation windows evaluated per epoch (drawn at random); 0: all.
    pub validation_windows: usize,
    /// Train on the 25 % subset of the training vehicles only.
    pub quarter: bool,
    /// Also train the mode the model ranks first ([`crate::train::loss`]); off for the shipped model.
    #[serde(default)]
    pub train_ranked_mode: bool,
    /// Train on the test split's windows too (the validation split still picks the epoch): for
    /// a shipped model, or for cross-validation folds whose test windows are elsewhere.
    #[serde(default)]
    pub every_window: bool,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            epochs: 4,
            warmup_epochs: 1,
            batch_size: 128,
            learning_rate: 1e-3,
            min_learning_rate: 1e-5,
            restart_epochs: 4,
            gradient_clip: 10.0,
            seed: 7,
            train_windows: 0,
            validation_windows: 4_000,
            quarter: false,
            train_ranked_mode: false,
            every_window: false,
        }
    }
}

/// What happened in one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochLog {
    /// 0-based epoch.
    pub epoch: usize,
    /// Mean training loss.
    pub loss: f64,
    /// Mean training ADE of the true maneuver's mode, metres.
    pub train_ade: f64,
    /// Validation RMSE at 1..5 s (most likely mode), metres.
    pub validation_rmse: [f64; 5],
    /// Validation minADE, metres.
    pub validation_min_ade: f64,
    /// Seconds the epoch took (training and validation).
    pub seconds: f64,
    /// Median seconds per training step (forward, backward, update).
    pub step_seconds: f64,
}
