//! Benchmarks of cogtraj; run them with `cargo bench -p cogtraj-perf`.
//!
//! - `round_trip`: perception -> server -> planner over shared memory and over zenoh, ping-pong
//!   (one frame in flight), for both server wait modes; p50 / p99 / p99.9 / max in microseconds.
#![deny(missing_docs)]
