//! The iceoryx2 services of one namespace, opened the same way by every participant.
//!
//! Each data service is paired with an event service of the same name: a sender notifies after
//! each sample, so receivers can sleep in a WaitSet or a listener instead of polling.

use cogtraj_proto::{AGENT_CAPACITY, AgentFrame, PredictionHeader, TargetPrediction, names};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

use crate::ClientError;

/// The publish-subscribe service of agent frames.
pub type AgentsService = publish_subscribe::PortFactory<ipc::Service, AgentFrame, ()>;

/// The publish-subscribe service of prediction sets: header as user header, targets as slice.
pub type PredictionsService = publish_subscribe::PortFactory<ipc::Service, [TargetPrediction], PredictionHeader>;

/// Prediction sets a subscriber of `cogtraj/<ns>/predictions` buffers before the oldest is
/// overwritten.
pub const SUBSCRIBER_BUFFER: usize = 4;

/// Most agent frames a subscriber of `cogtraj/<ns>/agents` can hold per perception publisher
/// between two reads (the server's own buffer is its `frame_buffer` key, at most this).
pub const MAX_FRAME_BUFFER: usize = 32;

/// Most subscribers per service (planners, recorders, the server).
pub const MAX_SUBSCRIBERS: usize = 8;

/// Most publishers per service (perception processes per namespace).
pub const MAX_PUBLISHERS: usize = 8;

/// A node for one participant, named after its role for `iox2 node list`.
///
/// # Errors
/// [`ClientError::Ipc`] when iceoryx2 cannot create the node.
pub fn node(role: &str) -> Result<Node<ipc::Service>, ClientError> {
    let name = NodeName::new(role).map_err(ClientError::ipc("name the node", role))?;
    NodeBuilder::new().name(&name).create::<ipc::Service>().map_err(ClientError::ipc("create a node", role))
}

fn service_name(name: &str) -> Result<ServiceName, ClientError> {
    ServiceName::new(name).map_err(ClientError::ipc("use the name", name))
}

/// Opens (or creates) the agent-frame service of a namespace.
///
/// # Errors
/// [`ClientError::Ipc`] when the service exists with an incompatible payload type or settings.
pub fn agents(node: &Node<ipc::Service>, namespace: &str) -> Result<AgentsService, ClientError> {
    let name = names::agents_service(namespace);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<AgentFrame>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(MAX_FRAME_BUFFER)
        .history_size(0)
        .max_publishers(MAX_PUBLISHERS)
        .max_subscribers(MAX_SUBSCRIBERS)
        .open_or_create()
        .map_err(ClientError::ipc("open the service", &name))
}

/// Opens (or creates) the prediction service of a namespace.
///
/// # Errors
/// [`ClientError::Ipc`] when the service exists with an incompatible payload type or settings.
pub fn predictions(node: &Node<ipc::Service>, namespace: &str) -> Result<PredictionsService, ClientError> {
    let name = names::predictions_service(namespace);
    node.service_builder(&service_name(&name)?)
        .publish_subscribe::<[TargetPrediction]>()
        .user_header::<PredictionHeader>()
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
        .history_size(0)
        .max_publishers(1)
        .max_subscribers(MAX_SUBSCRIBERS)
        .open_or_create()
        .map_err(ClientError::ipc("open the service", &name))
}

/// The largest prediction slice a publisher must be able to loan: one entry per agent.
pub const MAX_TARGETS: usize = AGENT_CAPACITY;

fn event(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, ClientError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(MAX_PUBLISHERS)
        .max_listeners(MAX_SUBSCRIBERS)
        .open_or_create()
        .map_err(ClientError::ipc("open the event service", name))
}

/// A notifier on the event service paired with `name`.
///
/// # Errors
/// [`ClientError::Ipc`] when the event service cannot be opened or has no room for a notifier.
pub fn notifier(node: &Node<ipc::Service>, name: &str) -> Result<Notifier<ipc::Service>, ClientError> {
    event(node, name)?.notifier_builder().create().map_err(ClientError::ipc("create a notifier", name))
}

/// A listener on the event service paired with `name`.
///
/// # Errors
/// [`ClientError::Ipc`] when the event service cannot be opened or has no room for a listener.
pub fn listener(node: &Node<ipc::Service>, name: &str) -> Result<Listener<ipc::Service>, ClientError> {
    event(node, name)?.listener_builder().create().map_err(ClientError::ipc("create a listener", name))
}
