//! Trained weights on disk: a directory with
//! - `model.bpk`: burn's burnpack record of the [`Network`];
//! - `model.safetensors`: the same tensors for other tools, named by their module path
//!   (`Cognitive.priority.lstm.input.weight`, ...; burn's `Linear` weights are `[d_input,
//!   d_output]`, so `y = x W + b`; see `models/weights/README.md`);
//! - `model.json`: the [`ModelCard`] (network config, input standardisation, training settings,
//!   data, command, git revision, per-epoch log).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::Device;
use serde::{Deserialize, Serialize};

use crate::net::input::InputScale;
use crate::net::{Network, NetworkConfig};
use crate::train::{EpochLog, TrainConfig};

/// The burnpack weights file in a weights directory.
pub const WEIGHTS_FILE: &str = "model.bpk";
/// The safetensors export.
pub const SAFETENSORS_FILE: &str = "model.safetensors";
/// The model card.
pub const CARD_FILE: &str = "model.json";

/// Why weights could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// A model card is not valid JSON of the expected form.
    #[error("{path}: not a model card: {source}")]
    Card {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// A weights file's SHA-256 digest is not the one its model card records (the file was
    /// changed, cut short or replaced).
    #[error("{path}: SHA-256 {found} does not match the model card's {expected}")]
    Digest {
        /// The file.
        path: PathBuf,
        /// The card's digest, hex.
        expected: String,
        /// The file's digest, hex.
        found: String,
    },
    /// A weights record could not be written or does not fit the network.
    #[error("{path}: {message}")]
    Record {
        /// The file or directory.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl WeightsError {
    /// An I/O error on `path`.
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Self::Io { path: path.to_path_buf(), source }
    }

    /// A record error on `path`.
    pub fn record(path: &Path, e: impl std::fmt::Display) -> Self {
        Self::Record { path: path.to_path_buf(), message: e.to_string() }
    }
}

/// What a weights directory records beside the tensors.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ModelCard {
    /// A short name (`cognitive`, `ablation-A`, `lstm`, ...).
    pub name: String,
    /// The network's configuration.
    pub network: NetworkConfig,
    /// Input standardisation fitted on the training windows.
    pub scale: InputScale,
    /// Training settings.
    pub train: TrainConfig,
    /// The dataset trained on: path and window specification, as given on the command line.
    pub data: String,
    /// The command that produced these weights.
    pub command: String,
    /// `git describe --always --dirty` of the tree that trained them.
    pub git_revision: String,
    /// The epoch whose weights were kept (best validation RMSE).
    pub best_epoch: Option<usize>,
    /// One entry per finished epoch.
    pub epochs: Vec<EpochLog>,
    /// Seconds spent in training epochs (including validation).
    pub train_seconds: f64,
    /// Seconds spent before the first epoch (features).
    pub setup_seconds: f64,
    /// SHA-256 of each weights file of the directory, hex, by file name: checked before the
    /// file is used (`cogtraj digest DIR` records them for a directory).
    #[serde(default)]
    pub digests: std::collections::BTreeMap<String, String>,
}

impl ModelCard {
    /// Reads a card.
    ///
    /// # Errors
    /// [`WeightsError::Io`] or [`WeightsError::Card`].
    pub fn read(path: &Path) -> Result<ModelCard, WeightsError> {
        let text = std::fs::read_to_string(path).map_err(|e| WeightsError::io(path, e))?;
        serde_json::from_str(&text).map_err(|source| WeightsError::Card { path: path.to_path_buf(), source })
    }

    /// Writes the card as pretty JSON.
    ///
    /// # Errors
    /// [`WeightsError::Io`].
    pub fn write(&self, path: &Path) -> Result<(), WeightsError> {
        let text = serde_json::to_string_pretty(self)
            .map_err(|source| WeightsError::Card { path: path.to_path_buf(), source })?;
        std::fs::write(path, text + "\n").map_err(|e| WeightsError::io(path, e))
    }
}

/// The SHA-256 of a file, hex.
///
/// # Errors
/// [`WeightsError::Io`] when it cannot be read.
pub fn digest_of(path: &Path) -> Result<String, WeightsError> {
    use sha2::Digest;
    let bytes = std::fs::read(path).map_err(|e| WeightsError::io(path, e))?;
    Ok(sha2::Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect())
}

impl ModelCard {
    /// Records the digests of the weights files in `dir`.
    ///
    /// # Errors
    /// [`WeightsError::Io`] when a file cannot be read.
    pub fn record_digests(&mut self, dir: &Path) -> Result<(), WeightsError> {
        self.digests.clear();
        for file in [WEIGHTS_FILE, SAFETENSORS_FILE] {
            self.digests.insert(file.to_string(), digest_of(&dir.join(file))?);
        }
        Ok(())
    }

    /// Checks `dir/file` against the digest this card records for it. A card without one (from
    /// before digests were recorded) passes, with a warning in the log.
    ///
    /// # Errors
    /// [`WeightsError::Digest`] on a mismatch, [`WeightsError::Io`] when the file cannot be read.
    pub fn verify(&self, dir: &Path, file: &str) -> Result<(), WeightsError> {
        let path = dir.join(file);
        let Some(expected) = self.digests.get(file) else {
            tracing::warn!(file = %path.display(), "the model card records no digest for this file; not checked");
            return Ok(());
        };
        let found = digest_of(&path)?;
        if &found != expected {
            return Err(WeightsError::Digest { path, expected: expected.clone(), found });
        }
        Ok(())
    }
}

/// Writes `network` and `card` into `dir` (created if missing), recording the new files'
/// digests in `card`.
///
/// # Errors
/// [`WeightsError`] when a file cannot be written.
pub fn save(network: &Network, card: &mut ModelCard, dir: &Path) -> Result<(), WeightsError> {
    std::fs::create_dir_all(dir).map_err(|e| WeightsError::io(dir, e))?;
    let weights = dir.join(WEIGHTS_FILE);
    network.clone().save_file(&weights).map_err(|e| WeightsError::record(&weights, e))?;
    let tensors = dir.join(SAFETENSORS_FILE);
    let mut store = SafetensorsStore::from_file(&tensors).metadata("model", card.name.clone()).overwrite(true);
    network.save_into(&mut store).map_err(|e| WeightsError::record(&tensors, e))?;
    card.record_digests(dir)?;
    card.write(&dir.join(CARD_FILE))
}

/// Reads the network and card of `dir` onto `device`.
///
/// # Errors
/// [`WeightsError`] for a missing file, a malformed card, or weights that do not fit the card's
/// network.
pub fn load(dir: &Path, device: &Device) -> Result<(Network, ModelCard), WeightsError> {
    let card = ModelCard::read(&dir.join(CARD_FILE))?;
    let weights = dir.join(WEIGHTS_FILE);
    if !weights.exists() {
        return Err(WeightsError::io(&weights, std::io::Error::from(std::io::ErrorKind::NotFound)));
    }
    card.verify(dir, WEIGHTS_FILE)?;
    let network = card.network.init(device).try_load_file(&weights).map_err(|e| WeightsError::record(&weights, e))?;
    Ok((network, card))
}
