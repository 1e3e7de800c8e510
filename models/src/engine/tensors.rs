//! The tensors of `model.safetensors`, read by name and checked against the shapes the model
//! card's configuration implies, so a retrained or resized network needs no engine change and
//! a mismatched file is refused with its name and the tensor at fault.

use std::path::{Path, PathBuf};

use safetensors::{Dtype, SafeTensors};

use super::linear::{Linear, Precision};
use super::norm::Affine;

/// Why the engine cannot be built from a weights directory.
#[derive(Debug, thiserror::Error)]
pub enum EngineError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a readable safetensors file (truncated, foreign, corrupt).
    #[error("{path}: not a safetensors file: {message}")]
    Format {
        /// The file.
        path: PathBuf,
        /// What the parser said.
        message: String,
    },
    /// A tensor the configuration needs is missing, not f32, or of another shape.
    #[error("{path}: tensor {name}: {problem}")]
    Tensor {
        /// The file.
        path: PathBuf,
        /// The tensor.
        name: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The model card names a network the engine does not run.
    #[error("{path}: {problem}")]
    Unsupported {
        /// The card.
        path: PathBuf,
        /// What is not supported.
        problem: String,
    },
    /// The model card could not be read.
    #[error(transparent)]
    Card(#[from] crate::weights::WeightsError),
}

/// The tensors of one safetensors file.
pub struct Tensors {
    path: PathBuf,
    bytes: Vec<u8>,
    /// `Cognitive` (the variant prefix of every name).
    prefix: String,
}

impl Tensors {
    /// Reads `path` whole and checks that it parses.
    ///
    /// # Errors
    /// [`EngineError::Io`] or [`EngineError::Format`].
    pub fn read(path: &Path, prefix: &str) -> Result<Tensors, EngineError> {
        let bytes = std::fs::read(path).map_err(|source| EngineError::Io { path: path.to_path_buf(), source })?;
        SafeTensors::deserialize(&bytes)
            .map_err(|e| EngineError::Format { path: path.to_path_buf(), message: e.to_string() })?;
        Ok(Tensors { path: path.to_path_buf(), bytes, prefix: prefix.to_string() })
    }

    fn error(&self, name: &str, problem: impl Into<String>) -> EngineError {
        EngineError::Tensor { path: self.path.clone(), name: name.to_string(), problem: problem.into() }
    }

    /// The tensor `<prefix>.<name>` as f32, checked to have `shape`.
    ///
    /// # Errors
    /// [`EngineError::Tensor`] when it is missing, not f32 or of another shape.
    pub fn get(&self, name: &str, shape: &[usize]) -> Result<Vec<f32>, EngineError> {
        let full = format!("{}.{name}", self.prefix);
        let file = SafeTensors::deserialize(&self.bytes)
            .map_err(|e| EngineError::Format { path: self.path.clone(), message: e.to_string() })?;
        let view = file.tensor(&full).map_err(|_| self.error(&full, "missing"))?;
        if view.dtype() != Dtype::F32 {
            return Err(self.error(&full, format!("is {:?}, not F32", view.dtype())));
        }
        if view.shape() != shape {
            return Err(self.error(&full, format!("has shape {:?}, the model card implies {shape:?}", view.shape())));
        }
        let values: Vec<f32> =
            view.data().chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect();
        if let Some(at) = values.iter().position(|v| !v.is_finite()) {
            return Err(self.error(&full, format!("holds a non-finite value at {at}")));
        }
        Ok(values)
    }

    /// The linear layer `<name>.weight [k, n]` with `<name>.bias [n]` (or none).
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn linear(
        &self,
        name: &str,
        k: usize,
        n: usize,
        bias: bool,
        precision: Precision,
    ) -> Result<Linear, EngineError> {
        let weight = self.get(&format!("{name}.weight"), &[k, n])?;
        let bias = if bias { Some(self.get(&format!("{name}.bias"), &[n])?) } else { None };
        Ok(Linear::new(weight, bias, k, n, precision))
    }

    /// The norm parameters `<name>.gamma` and `<name>.beta`, `[channels]` each.
    ///
    /// # Errors
    /// As [`Tensors::get`].
    pub fn affine(&self, name: &str, channels: usize) -> Result<Affine, EngineError> {
        Ok(Affine {
            gamma: self.get(&format!("{name}.gamma"), &[channels])?,
            beta: self.get(&format!("{name}.beta"), &[channels])?,
        })
    }
}
