//! Trajectory predictors of cogtraj and the scene memory they read.
//!
//! The server feeds every accepted frame into a [`Scene`] (each agent's recent states), then asks
//! a [`Predictor`] to update its features and to predict all targets of the frame in one batch.
//! This crate holds the [`Predictor`] trait and its implementations (today the physics
//! baselines, [`Extrapolation`]), the datasets ([`data`]), the cognitive features ([`features`]),
//! the paper's network in burn ([`net`]), its training ([`train`]) and weights ([`weights`]),
//! and the evaluation protocol ([`eval`]).
//!
//! ```
//! use cogtraj_models::{Extrapolation, Frame, Predictor, Scene};
//! use cogtraj_proto::{AgentKind, AgentState, TargetPrediction};
//!
//! let mut scene = Scene::new(16);
//! let car = AgentState::new(1, AgentKind::Human).with_position(100.0, 0.0).with_velocity(20.0, 0.0);
//! scene.observe(1_000_000_000, [&car]);
//!
//! let mut predictor = Extrapolation::constant_velocity();
//! let mut out = [TargetPrediction::default()];
//! predictor.predict(&Frame::new(0, &scene, &[1]), &mut out).unwrap();
//! // One second ahead (step index 4 at 5 Hz) the car is 20 m further.
//! assert!((out[0].modes[0][4].mu_s - 120.0).abs() < 1e-4);
//! ```
#![deny(missing_docs)]

pub mod baseline;
pub mod cognitive;
pub mod data;
pub mod engine;
pub mod eval;
pub mod features;
pub mod helper;
pub mod net;
#[cfg(feature = "plot")]
pub mod plot;
mod predictor;
pub mod random;
mod scene;
pub mod train;
pub mod weights;

pub use baseline::{Extrapolation, Motion, UncertaintyGrowth};
pub use cognitive::CognitivePredictor;
pub use predictor::{Frame, PredictError, Predictor, rehearse_step};
pub use scene::{AgentTrack, Scene, TimedState};
