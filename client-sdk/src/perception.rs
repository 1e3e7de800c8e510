//! [`PerceptionPublisher`]: writes agent frames into shared memory for the server.

use std::ops::{Deref, DerefMut};

use cogtraj_proto::{AgentFrame, names, now_ns};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::publisher::PublisherCreateError;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;

use crate::error::checked_namespace;
use crate::services::Opening;
use crate::{ClientError, services};

/// Publishes the agent frames of one perception stream.
///
/// Frames are loaned from shared memory, written in place and sent without a copy; each send also
/// notifies the server's listener. Sequence numbers count up from 0 per publisher.
pub struct PerceptionPublisher {
    service: String,
    stream_id: u32,
    next_sequence: u64,
    publisher: Publisher<ipc::Service, AgentFrame, ()>,
    notifier: Notifier<ipc::Service>,
    // Dropped last: ports must go before the node that owns them.
    _node: Node<ipc::Service>,
}

impl PerceptionPublisher {
    /// A publisher for stream `stream_id` of a namespace.
    ///
    /// # Errors
    /// [`ClientError::InvalidNamespace`]; [`ClientError::Limit`] when the namespace already has as
    /// many perception publishers as its service allows ([`services::ServiceLimits`]);
    /// [`ClientError::Ipc`] when the services cannot be opened.
    pub fn new(namespace: &str, stream_id: u32) -> Result<Self, ClientError> {
        let namespace = checked_namespace(namespace)?;
        let node = services::node("cogtraj-perception")?;
        let service = names::agents_service(namespace);
        let agents = services::agents(&node, namespace, Opening::Join)?;
        let limit = agents.static_config().max_publishers();
        let publisher = agents.publisher_builder().create().map_err(|e| match e {
            PublisherCreateError::ExceedsMaxSupportedPublishers => {
                ClientError::limit(&service, "perception publishers", limit, "limits.perception_publishers")
            }
            other => ClientError::ipc("create a publisher", &service)(other),
        })?;
        let notifier = services::notifier(&node, &service, Opening::Join)?;
        Ok(Self { service, stream_id, next_sequence: 0, publisher, notifier, _node: node })
    }

    /// The sequence number the next loaned frame gets.
    pub fn next_sequence(&self) -> u64 {
        self.next_sequence
    }

    /// Loans an empty frame in shared memory, stamped with the stream id, the next sequence number
    /// and the current time ([`now_ns`]); every agent is a target until
    /// [`AgentFrame::select_targets`] says otherwise.
    ///
    /// # Errors
    /// [`ClientError::Ipc`] when no sample can be loaned (too many loans outstanding).
    pub fn loan(&mut self) -> Result<FrameLoan<'_>, ClientError> {
        let mut sample = self.publisher.loan_uninit().map_err(ClientError::ipc("loan a frame", &self.service))?;
        // SAFETY: placement_default initialises every field of the AgentFrame in place, so the
        // sample is fully initialised before `assume_init`.
        let mut sample = unsafe {
            AgentFrame::placement_default(sample.payload_mut().as_mut_ptr());
            sample.assume_init()
        };
        let frame = sample.payload_mut();
        frame.stream_id = self.stream_id;
        frame.sequence = self.next_sequence;
        frame.timestamp_ns = now_ns();
        Ok(FrameLoan { sample, publisher: self })
    }
}

/// A frame loaned from shared memory; dereferences to [`AgentFrame`]. Dropping it without
/// [`FrameLoan::send`] returns the memory and sends nothing.
pub struct FrameLoan<'a> {
    sample: SampleMut<ipc::Service, AgentFrame, ()>,
    publisher: &'a mut PerceptionPublisher,
}

impl FrameLoan<'_> {
    /// Sends the frame to every subscriber and wakes them; returns its sequence number.
    ///
    /// # Errors
    /// [`ClientError::Ipc`] when delivery or the notification fails.
    pub fn send(self) -> Result<u64, ClientError> {
        let publisher = self.publisher;
        let sequence = self.sample.payload().sequence;
        self.sample.send().map_err(ClientError::ipc("send a frame", &publisher.service))?;
        publisher.next_sequence = sequence.wrapping_add(1);
        publisher.notifier.notify().map_err(ClientError::ipc("notify the frame", &publisher.service))?;
        Ok(sequence)
    }
}

impl Deref for FrameLoan<'_> {
    type Target = AgentFrame;

    fn deref(&self) -> &AgentFrame {
        self.sample.payload()
    }
}

impl DerefMut for FrameLoan<'_> {
    fn deref_mut(&mut self) -> &mut AgentFrame {
        self.sample.payload_mut()
    }
}
