//! Physics baselines: predictors without learned parameters, the floor every model must beat.

pub mod constant_velocity;
