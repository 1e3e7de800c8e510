//! [`PlannerSubscriber`]: reads prediction sets from shared memory.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use cogtraj_proto::{PredictionHeader, TargetPrediction, names};
use iceoryx2::node::NodeWaitFailure;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;

use crate::error::checked_namespace;
use crate::sequence_gaps::SequenceGaps;
use crate::services::Opening;
use crate::{ClientError, services};

/// A prediction set in shared memory, borrowed until dropped.
pub struct PredictionSample(Sample<ipc::Service, [TargetPrediction], PredictionHeader>);

impl PredictionSample {
    /// Which frame it answers, which model, what cost.
    pub fn header(&self) -> &PredictionHeader {
        self.0.user_header()
    }

    /// One prediction per target.
    pub fn targets(&self) -> &[TargetPrediction] {
        self.0.payload()
    }
}

/// Receives the server's prediction sets from shared memory without copying them.
pub struct PlannerSubscriber {
    service: String,
    gaps: RefCell<SequenceGaps>,
    subscriber: Subscriber<ipc::Service, [TargetPrediction], PredictionHeader>,
    listener: Listener<ipc::Service>,
    _node: Node<ipc::Service>,
}

impl PlannerSubscriber {
    /// A subscriber to the predictions of a namespace. Sets published before it exists are not
    /// received.
    ///
    /// # Errors
    /// [`ClientError::InvalidNamespace`]; [`ClientError::Limit`] when the service already has as
    /// many subscribers as it allows ([`services::ServiceLimits`]); [`ClientError::Ipc`] when the
    /// services cannot be opened.
    pub fn new(namespace: &str) -> Result<Self, ClientError> {
        let namespace = checked_namespace(namespace)?;
        let node = services::node("cogtraj-planner")?;
        let service = names::predictions_service(namespace);
        let predictions = services::predictions(&node, namespace, Opening::Join)?;
        let limit = predictions.static_config().max_subscribers();
        let subscriber = predictions.subscriber_builder().create().map_err(|e| match e {
            SubscriberCreateError::ExceedsMaxSupportedSubscribers => {
                ClientError::limit(&service, "subscribers (planners and the like)", limit, "limits.subscribers")
            }
            other => ClientError::ipc("create a subscriber", &service)(other),
        })?;
        let listener = services::listener(&node, &service, Opening::Join)?;
        Ok(Self { service, gaps: RefCell::default(), subscriber, listener, _node: node })
    }

    /// The oldest unread prediction set, if any; never blocks.
    ///
    /// # Errors
    /// [`ClientError::Ipc`] when the subscriber lost its connection to shared memory.
    pub fn receive(&self) -> Result<Option<PredictionSample>, ClientError> {
        let sample = self.subscriber.receive().map_err(ClientError::ipc("receive", &self.service))?;
        let sample = sample.map(PredictionSample);
        if let Some(s) = &sample {
            let h = s.header();
            self.gaps.borrow_mut().saw(h.stream_id, h.sequence);
        }
        Ok(sample)
    }

    /// Sets this subscriber never saw between two it did, counted from the sequence gaps of each
    /// stream: its own buffer overflowing while it did not read (the oldest set is overwritten;
    /// the service's `planner_buffer` deep, [`services::ServiceLimits`]), and frames the server refused or lost (which the
    /// server's counters say). Loss after the last set received shows with the next one.
    pub fn sets_missed(&self) -> u64 {
        self.gaps.borrow().missed()
    }

    /// Whether the process was asked to stop (SIGINT or SIGTERM, as iceoryx2 records them).
    fn termination_requested(&self) -> bool {
        matches!(self._node.wait(Duration::ZERO), Err(NodeWaitFailure::TerminationRequest))
    }

    /// The oldest unread prediction set, waiting up to `timeout` for one to arrive; `None` when
    /// none came. Signals other than SIGINT and SIGTERM do not end the wait.
    ///
    /// # Errors
    /// [`ClientError::Ipc`] when receiving or waiting fails.
    pub fn receive_timeout(&self, timeout: Duration) -> Result<Option<PredictionSample>, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(sample) = self.receive()? {
                return Ok(Some(sample));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(None);
            }
            match self.listener.timed_wait(|_| {}, left) {
                Ok(_) => {}
                // A signal other than SIGINT or SIGTERM (SIGCONT, SIGCHLD, ...) cut the wait
                // short: wait again. A termination request ends it with the error.
                Err(ListenerWaitError::InterruptSignal) if !self.termination_requested() => {}
                Err(error) => return Err(ClientError::ipc("wait for predictions", &self.service)(error)),
            }
        }
    }
}
