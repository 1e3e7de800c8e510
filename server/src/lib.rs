//! The cogtraj inference server.
//!
//! Perception publishes [`AgentFrame`](cogtraj_proto::AgentFrame)s into iceoryx2 shared memory
//! (`cogtraj/<namespace>/agents`). The [`Server`] wakes on each frame (WaitSet on the paired event
//! service, or busy polling), admits it ([`admission`]), appends it to the stream's
//! [`Scene`](cogtraj_models::Scene), lets the [`Predictor`](cogtraj_models::Predictor) update its
//! features and predict every target in one batch, and publishes the prediction set to shared
//! memory (`cogtraj/<namespace>/predictions`) and zenoh (same key). Stage latencies go into
//! HdrHistograms ([`metrics`]), answered on the zenoh queryable `cogtraj/<namespace>/metrics`.
//!
//! ```no_run
//! use std::sync::atomic::AtomicBool;
//! use cogtraj_server::{Server, config::RawConfig};
//!
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! let config = RawConfig::defaults().validate()?;
//! let mut server = Server::new(config)?;
//! server.run(&AtomicBool::new(false))?; // until SIGINT or SIGTERM
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

pub mod admission;
pub mod cli;
pub mod config;
mod demo;
pub mod metrics;
mod outputs;
pub mod process;
mod server;

pub use outputs::PublishError;
pub use server::{RESET_AFTER_BEHIND, Server, predictor_for};

/// Why the server could not start or stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// An iceoryx2 service or port (shared through the client SDK's service definitions).
    #[error(transparent)]
    Client(#[from] cogtraj_client::ClientError),
    /// A zenoh declaration.
    #[error("zenoh could not {op} on {key:?}: {source}")]
    Zenoh {
        /// What was attempted.
        op: &'static str,
        /// The key expression.
        key: String,
        /// zenoh's error.
        source: zenoh::Error,
    },
    /// Waiting for frames failed.
    #[error("{0}")]
    Wait(String),
    /// The cognitive model could not be loaded.
    #[error("cannot load the cognitive model: {0}")]
    Model(#[from] cogtraj_models::engine::EngineError),
}
