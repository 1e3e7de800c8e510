//! Wire types of cogtraj.
//!
//! Perception writes [`AgentFrame`]s (one scene snapshot of up to [`AGENT_CAPACITY`] agents) into
//! iceoryx2 shared memory; the server answers each accepted frame with a prediction set: a
//! [`PredictionHeader`] and one [`TargetPrediction`] per target. The same prediction set travels to
//! remote subscribers over zenoh in the [`PredictionSet`] form, encoded by [`codec`].
//!
//! Units everywhere: metres, metres per second, metres per second squared, nanoseconds. Positions
//! are road-aligned: `s` is the longitudinal coordinate along the road (growing in the driving
//! direction), `d` the lateral one (growing to the left).
//!
//! ```
//! use cogtraj_proto::{AgentFrame, AgentKind, AgentState};
//!
//! let mut frame = AgentFrame::default();
//! frame.stream_id = 7;
//! frame.push(AgentState::new(1, AgentKind::Human).with_position(120.0, 1.8).with_velocity(28.0, 0.0))
//!     .expect("room for one agent");
//! assert_eq!(frame.agents().map(|agents| agents.len()), Some(1));
//! ```
#![deny(missing_docs)]

mod agent;
pub mod codec;
mod frame;
pub mod metrics;
pub mod names;
mod prediction;
pub mod ros2;

pub use agent::{AgentKind, AgentState, UnknownAgentKind};
pub use frame::{AGENT_CAPACITY, AgentFrame, CapacityExceeded, TargetSelection};
pub use prediction::{
    BehaviourScores, FUTURE_STEPS, GaussianStep, MAX_MODES, ModelId, PredictionHeader, PredictionSet,
    PredictionSetView, STEP_SECONDS, SafetyScores, StageTimings, TargetPrediction,
};

/// Nanoseconds since the UNIX epoch on the system clock: the time base of every timestamp on the
/// wire, shared by all processes of one machine (and across machines whose clocks are synchronised).
pub fn now_ns() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_nanos() as u64).unwrap_or(0)
}

/// The directory of the calling package, as a `PathBuf`: cargo's `CARGO_MANIFEST_DIR` of the
/// running process (set by `cargo test`, `cargo bench` and `cargo run`), else the one the caller
/// was compiled in. The run-time value comes first because cargo reuses compiled artifacts
/// across checkouts at other paths that share a target directory, where the compile-time path
/// names the checkout that built them. For tests, benchmarks and examples that read the
/// repository's files.
#[macro_export]
macro_rules! package_dir {
    () => {
        ::std::env::var_os("CARGO_MANIFEST_DIR")
            .map_or_else(|| ::std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")), ::std::path::PathBuf::from)
    };
}
