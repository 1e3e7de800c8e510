//! The iceoryx2 services of one namespace, opened the same way by every participant.
//!
//! Each data service is paired with an event service of the same name: a sender notifies after
//! each sample, so receivers can sleep in a WaitSet or a listener instead of polling.
//!
//! Who creates a service sets its limits ([`ServiceLimits`]): the server, from its `[limits]`
//! configuration, or a client that starts first, with [`ServiceLimits::default`]. Clients join a
//! service as it is ([`Opening::Join`]), so it does not matter who starts first; the server
//! requires its configured limits ([`Opening::Require`]) and is refused with
//! [`ClientError::Settings`], naming the setting, when an earlier creator chose smaller ones.

use cogtraj_proto::{AGENT_CAPACITY, AgentFrame, PredictionHeader, TargetPrediction, names};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{PublishSubscribeCreateError, PublishSubscribeOpenError};
use iceoryx2::service::port_factory::{event, publish_subscribe};

use crate::ClientError;

/// The publish-subscribe service of agent frames.
pub type AgentsService = publish_subscribe::PortFactory<ipc::Service, AgentFrame, ()>;

/// The publish-subscribe service of prediction sets: header as user header, targets as slice.
pub type PredictionsService = publish_subscribe::PortFactory<ipc::Service, [TargetPrediction], PredictionHeader>;

/// The event service paired with a data service.
pub type EventService = event::PortFactory<ipc::Service>;

/// The limits a namespace's services are created with. An operator changes them in the server's
/// configuration: the `[limits]` table, and `frame_buffer`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServiceLimits {
    /// Perception publishers per namespace (processes, not streams: one publisher may send many
    /// streams).
    pub perception_publishers: usize,
    /// Subscribers per service: planners and recorders of the predictions; the server and
    /// recorders of the agent frames.
    pub subscribers: usize,
    /// Most agent frames a subscriber of `cogtraj/<ns>/agents` may buffer per publisher (the
    /// server creates it with its `frame_buffer` key, or 32 if that is less).
    pub frame_buffer: usize,
    /// Prediction sets each subscriber of `cogtraj/<ns>/predictions` buffers before the oldest is
    /// overwritten (counted by [`crate::PlannerSubscriber::sets_missed`]).
    pub planner_buffer: usize,
}

impl Default for ServiceLimits {
    /// 8 perception processes, 8 subscribers, 32 frames, 16 sets (one per stream of the default
    /// 16, so a period's burst fits).
    fn default() -> Self {
        Self { perception_publishers: 8, subscribers: 8, frame_buffer: 32, planner_buffer: 16 }
    }
}

impl ServiceLimits {
    /// Nodes that may open a service at once: every port in its own process, and the server.
    fn max_nodes(&self) -> usize {
        self.perception_publishers + self.subscribers + 1
    }
}

/// How a participant opens a service.
#[derive(Debug, Clone, Copy)]
pub enum Opening<'a> {
    /// As it is, whatever limits its creator chose; created with [`ServiceLimits::default`] when
    /// it does not exist yet. What clients do.
    Join,
    /// With at least these limits; created with them when it does not exist yet. What the
    /// server does.
    Require(&'a ServiceLimits),
}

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

/// The first of `(config key, existing, required)` where the existing service offers less.
fn first_short(name: &str, checks: [(&'static str, usize, usize); 3]) -> Option<ClientError> {
    checks.into_iter().find(|&(_, existing, required)| existing < required).map(|(setting, existing, required)| {
        ClientError::Settings { service: name.to_owned(), setting, existing, required }
    })
}

/// An open error that may mean "no such service yet".
trait Missing {
    fn does_not_exist(&self) -> bool;
}

/// A create error that may mean "someone else created it first".
trait Taken {
    fn already_exists(&self) -> bool;
}

impl Missing for PublishSubscribeOpenError {
    fn does_not_exist(&self) -> bool {
        matches!(self, Self::DoesNotExist)
    }
}

impl Missing for EventOpenError {
    fn does_not_exist(&self) -> bool {
        matches!(self, Self::DoesNotExist)
    }
}

impl Taken for PublishSubscribeCreateError {
    fn already_exists(&self) -> bool {
        matches!(self, Self::AlreadyExists)
    }
}

impl Taken for EventCreateError {
    fn already_exists(&self) -> bool {
        matches!(self, Self::AlreadyExists)
    }
}

/// Opens a service as `opening` says: `open` opens it as it is, `create` creates it with the
/// given limits, `require` opens or creates it with required limits, and `short` names what an
/// existing service lacks. A creator racing with another is retried as an opener.
fn open_service<S, O, C, OC>(
    name: &str,
    opening: Opening<'_>,
    open: impl Fn() -> Result<S, O>,
    create: impl Fn(&ServiceLimits) -> Result<S, C>,
    require: impl Fn(&ServiceLimits) -> Result<S, OC>,
    short: impl Fn(&S, &ServiceLimits) -> Option<ClientError>,
) -> Result<S, ClientError>
where
    O: Missing + std::error::Error + Send + Sync + 'static,
    C: Taken + std::error::Error + Send + Sync + 'static,
    OC: std::error::Error + Send + Sync + 'static,
{
    match opening {
        Opening::Require(limits) => require(limits).map_err(|error| {
            // Name the setting an earlier creator chose too small, when that is why.
            match open() {
                Ok(existing) => short(&existing, limits),
                Err(_) => None,
            }
            .unwrap_or_else(|| ClientError::ipc("open the service", name)(error))
        }),
        Opening::Join => {
            let mut attempts = 0;
            loop {
                match open() {
                    Ok(service) => return Ok(service),
                    Err(e) if !e.does_not_exist() => return Err(ClientError::ipc("open the service", name)(e)),
                    Err(_) => {}
                }
                match create(&ServiceLimits::default()) {
                    Ok(service) => return Ok(service),
                    Err(e) if e.already_exists() && attempts < 3 => attempts += 1,
                    Err(e) => return Err(ClientError::ipc("create the service", name)(e)),
                }
            }
        }
    }
}

/// Opens (or creates) the agent-frame service of a namespace.
///
/// # Errors
/// [`ClientError::Settings`] when the service exists with smaller limits than required;
/// [`ClientError::Ipc`] when it exists with another payload type or cannot be created.
pub fn agents(node: &Node<ipc::Service>, namespace: &str, opening: Opening<'_>) -> Result<AgentsService, ClientError> {
    let name = names::agents_service(namespace);
    let sn = service_name(&name)?;
    let builder = || node.service_builder(&sn).publish_subscribe::<AgentFrame>();
    let with = |limits: &ServiceLimits| {
        builder()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(limits.frame_buffer)
            .history_size(0)
            .max_publishers(limits.perception_publishers)
            .max_subscribers(limits.subscribers)
            .max_nodes(limits.max_nodes())
    };
    open_service(
        &name,
        opening,
        || builder().open(),
        |limits| with(limits).create(),
        |limits| with(limits).open_or_create(),
        |s, limits| {
            let c = s.static_config();
            first_short(
                &name,
                [
                    ("limits.perception_publishers", c.max_publishers(), limits.perception_publishers),
                    ("limits.subscribers", c.max_subscribers(), limits.subscribers),
                    ("frame_buffer", c.subscriber_max_buffer_size(), limits.frame_buffer),
                ],
            )
        },
    )
}

/// Opens (or creates) the prediction service of a namespace.
///
/// # Errors
/// [`ClientError::Settings`] when the service exists with smaller limits than required;
/// [`ClientError::Ipc`] when it exists with another payload type or cannot be created.
pub fn predictions(
    node: &Node<ipc::Service>,
    namespace: &str,
    opening: Opening<'_>,
) -> Result<PredictionsService, ClientError> {
    let name = names::predictions_service(namespace);
    let sn = service_name(&name)?;
    let builder =
        || node.service_builder(&sn).publish_subscribe::<[TargetPrediction]>().user_header::<PredictionHeader>();
    let with = |limits: &ServiceLimits| {
        builder()
            .enable_safe_overflow(true)
            .subscriber_max_buffer_size(limits.planner_buffer)
            .history_size(0)
            .max_publishers(1)
            .max_subscribers(limits.subscribers)
            .max_nodes(limits.max_nodes())
    };
    open_service(
        &name,
        opening,
        || builder().open(),
        |limits| with(limits).create(),
        |limits| with(limits).open_or_create(),
        |s, limits| {
            let c = s.static_config();
            first_short(
                &name,
                [
                    ("limits.subscribers", c.max_subscribers(), limits.subscribers),
                    ("limits.planner_buffer", c.subscriber_max_buffer_size(), limits.planner_buffer),
                    ("limits.subscribers", c.max_nodes(), limits.max_nodes()),
                ],
            )
        },
    )
}

/// The largest prediction slice a publisher must be able to loan: one entry per agent.
pub const MAX_TARGETS: usize = AGENT_CAPACITY;

/// Opens (or creates) the event service paired with the data service `name`: notifiers for its
/// publishers, listeners for its subscribers.
///
/// # Errors
/// As [`agents`].
pub fn event(node: &Node<ipc::Service>, name: &str, opening: Opening<'_>) -> Result<EventService, ClientError> {
    let sn = service_name(name)?;
    let builder = || node.service_builder(&sn).event();
    let with = |limits: &ServiceLimits| {
        builder()
            .max_notifiers(limits.perception_publishers)
            .max_listeners(limits.subscribers)
            .max_nodes(limits.max_nodes())
    };
    open_service(
        name,
        opening,
        || builder().open(),
        |limits| with(limits).create(),
        |limits| with(limits).open_or_create(),
        |s, limits| {
            let c = s.static_config();
            first_short(
                name,
                [
                    ("limits.perception_publishers", c.max_notifiers(), limits.perception_publishers),
                    ("limits.subscribers", c.max_listeners(), limits.subscribers),
                    ("limits.subscribers", c.max_nodes(), limits.max_nodes()),
                ],
            )
        },
    )
}

/// A notifier on the event service paired with `name`.
///
/// # Errors
/// [`ClientError::Limit`] when the event service has no room for another notifier;
/// [`ClientError::Ipc`] when it cannot be opened.
pub fn notifier(
    node: &Node<ipc::Service>,
    name: &str,
    opening: Opening<'_>,
) -> Result<Notifier<ipc::Service>, ClientError> {
    let service = event(node, name, opening)?;
    let limit = service.static_config().max_notifiers();
    service.notifier_builder().create().map_err(|e| match e {
        iceoryx2::port::notifier::NotifierCreateError::ExceedsMaxSupportedNotifiers => {
            ClientError::limit(name, "notifiers (perception publishers)", limit, "limits.perception_publishers")
        }
        other => ClientError::ipc("create a notifier", name)(other),
    })
}

/// A listener on the event service paired with `name`.
///
/// # Errors
/// [`ClientError::Limit`] when the event service has no room for another listener;
/// [`ClientError::Ipc`] when it cannot be opened.
pub fn listener(
    node: &Node<ipc::Service>,
    name: &str,
    opening: Opening<'_>,
) -> Result<Listener<ipc::Service>, ClientError> {
    let service = event(node, name, opening)?;
    let limit = service.static_config().max_listeners();
    service.listener_builder().create().map_err(|e| match e {
        iceoryx2::port::listener::ListenerCreateError::ExceedsMaxSupportedListeners => {
            ClientError::limit(name, "listeners (subscribers)", limit, "limits.subscribers")
        }
        other => ClientError::ipc("create a listener", name)(other),
    })
}
