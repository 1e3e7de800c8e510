//! Client SDK of cogtraj.
//!
//! - [`PerceptionPublisher`]: loan an [`AgentFrame`](cogtraj_proto::AgentFrame) in shared memory,
//!   write the agents in place, send it and wake the server.
//! - [`PlannerSubscriber`]: receive prediction sets from shared memory, blocking with a timeout
//!   or not at all, without copying them.
//! - [`RemoteSubscriber`]: receive prediction sets over zenoh, blocking or async, and query the
//!   server's metrics.
//! - [`HighwayScene`]: a deterministic synthetic multi-lane highway to drive all of the above
//!   without a perception stack.
//!
//! The iceoryx2 services are defined once, in [`services`], and used by the server as well, so both
//! sides always agree on names, payload types and quality-of-service settings.
//!
//! ```no_run
//! use std::time::Duration;
//! use cogtraj_client::{PerceptionPublisher, PlannerSubscriber};
//! use cogtraj_proto::{AgentKind, AgentState};
//!
//! # fn main() -> Result<(), cogtraj_client::ClientError> {
//! let planner = PlannerSubscriber::new("default")?;
//! let mut perception = PerceptionPublisher::new("default", 0)?;
//! let mut frame = perception.loan()?;
//! frame.push(AgentState::new(1, AgentKind::Human).with_velocity(25.0, 0.0)).unwrap();
//! frame.send()?;
//! if let Some(set) = planner.receive_timeout(Duration::from_millis(100))? {
//!     println!("frame {} answered for {} targets", set.header().sequence, set.targets().len());
//! }
//! # Ok(())
//! # }
//! ```
#![deny(missing_docs)]

mod error;
mod perception;
mod planner;
mod remote;
mod replay;
mod sequence_gaps;
pub mod services;
mod zenoh_endpoints;
mod zenoh_security;

pub use error::ClientError;
pub use perception::{FrameLoan, PerceptionPublisher};
pub use planner::{PlannerSubscriber, PredictionSample};
pub use remote::RemoteSubscriber;
pub use replay::{HighwayConfig, HighwayScene};
pub use zenoh_endpoints::{ZenohEndpoints, ZenohMode};
pub use zenoh_security::{AccessControl, SecurityError, TlsFiles, ZenohSecurity};
