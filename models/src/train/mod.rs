//! Training (`cogtraj train`): Adam, cosine annealing with warm restarts, gradient clipping, an
//! MSE warm-up then the Kendall-weighted objective ([`loss`]); validation every epoch, the best
//! epoch kept, a checkpoint after every epoch to resume from, and everything seeded.
//!
//! The train windows are shuffled by a seeded hash and the first `train_windows` kept; each epoch
//! visits them in an order drawn from `seed + epoch`, so a resumed run sees the same batches as
//! an uninterrupted one.

//! The settings and epoch logs ([`TrainConfig`], [`EpochLog`]) are always built, since every
//! model card records them; the loop itself needs the `train` feature (burn's autodiff and
//! optimisers), which the server does not enable.

mod config;
#[cfg(feature = "train")]
pub mod loss;
#[cfg(feature = "train")]
mod run;
#[cfg(feature = "train")]
pub mod schedule;

pub use config::{EpochLog, TrainConfig};
#[cfg(feature = "train")]
pub use run::*;
