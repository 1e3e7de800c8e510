//! Data: trajectories from recorded and simulated traffic, and the windows the model learns from.
//!
//! Every source is read into one representation, [`Recording`]s of [`Track`]s of timed road-aligned
//! states. Loaders: [`ngsim`] (trajectory CSV), [`highd`] (tracks, tracksMeta, recordingMeta),
//! [`commonroad`] (2020a scenario XML), [`fcd`] (SUMO floating-car data CSV); [`sumo`] generates
//! mixed-autonomy traffic with Eclipse SUMO. [`windows`] resamples recordings to 5 Hz and cuts
//! the 16 + 25 step windows with their neighbour grid and maneuver labels; [`split`] assigns
//! vehicles to train / validation / test; [`cache`] stores a [`windows::Dataset`] in a compact
//! versioned file; [`stats`] summarises it.

mod assemble;
pub mod cache;
pub mod commonroad;
mod error;
pub mod fcd;
pub mod highd;
pub mod ngsim;
pub mod split;
pub mod stats;
pub mod sumo;
mod track;
pub mod windows;

pub use error::DataError;
pub use track::{DriverProfile, Recording, Source, Track, TrackPoint, finite_differences};
