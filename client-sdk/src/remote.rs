//! [`RemoteSubscriber`]: receives prediction sets over zenoh and queries the server's metrics.

use std::sync::{Mutex, PoisonError};
use std::time::{Duration, Instant};

use cogtraj_proto::metrics::MetricsReport;
use cogtraj_proto::{PredictionSet, codec, names};
use zenoh::Wait;
use zenoh::handlers::FifoChannelHandler;
use zenoh::pubsub::Subscriber;
use zenoh::sample::Sample;

use crate::error::checked_namespace;
use crate::sequence_gaps::SequenceGaps;
use crate::{ClientError, ZenohEndpoints};

/// Receives the server's prediction sets over zenoh, on any host that reaches the server.
///
/// A payload the codec refuses comes back as [`ClientError::Decode`]; the subscriber stays usable
/// and the next call returns the next set.
pub struct RemoteSubscriber {
    key: String,
    gaps: Mutex<SequenceGaps>,
    metrics_key: String,
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    session: zenoh::Session,
}

impl RemoteSubscriber {
    /// Opens a zenoh session with `endpoints` and subscribes to the predictions of a namespace.
    ///
    /// # Errors
    /// [`ClientError::InvalidNamespace`], or [`ClientError::Zenoh`] when the session or the
    /// subscriber cannot be created.
    pub fn new(namespace: &str, endpoints: &ZenohEndpoints) -> Result<Self, ClientError> {
        Self::on(checked_namespace(namespace)?, endpoints)
    }

    /// Opens a zenoh session with `endpoints` and subscribes to the predictions of every
    /// namespace, with one key expression (`cogtraj/*/predictions`): one consumer of several
    /// servers, each serving its own streams. [`Self::recv_from_timeout`] says which namespace a
    /// set came from; [`Self::metrics_of_every_server`] asks them all at once.
    ///
    /// # Errors
    /// As [`Self::new`].
    pub fn every_namespace(endpoints: &ZenohEndpoints) -> Result<Self, ClientError> {
        Self::on(names::EVERY_NAMESPACE, endpoints)
    }

    fn on(namespace: &str, endpoints: &ZenohEndpoints) -> Result<Self, ClientError> {
        let key = names::predictions_service(namespace);
        let session = endpoints.open()?;
        let subscriber =
            session.declare_subscriber(&key).wait().map_err(ClientError::zenoh("declare a subscriber", &key))?;
        Ok(Self { metrics_key: names::metrics_key(namespace), key, gaps: Mutex::default(), subscriber, session })
    }

    fn decode(&self, sample: Sample) -> Result<PredictionSet, ClientError> {
        let set = codec::decode_prediction_set(&sample.payload().to_bytes())
            .map_err(|source| ClientError::Decode { key: self.key.clone(), source })?;
        self.gaps.lock().unwrap_or_else(PoisonError::into_inner).saw(set.header.stream_id, set.header.sequence);
        Ok(set)
    }

    /// Sets this subscriber never saw between two it did, counted from the sequence gaps of each
    /// stream: sets zenoh dropped on the way (its congestion control drops rather than stall the
    /// server when this subscriber or its link is slow, and the server cannot see that drop), and
    /// frames the server refused or lost (which its own counters say). Loss after the last set
    /// received shows with the next one. For a subscriber of [`Self::every_namespace`], streams of
    /// the same id on different servers count as one.
    pub fn sets_missed(&self) -> u64 {
        self.gaps.lock().unwrap_or_else(PoisonError::into_inner).missed()
    }

    /// The next prediction set if one is queued; never blocks.
    ///
    /// # Errors
    /// [`ClientError::Decode`] for a refused payload, [`ClientError::Zenoh`] when the session closed.
    pub fn try_recv(&self) -> Result<Option<PredictionSet>, ClientError> {
        match self.subscriber.try_recv().map_err(ClientError::zenoh("receive", &self.key))? {
            Some(sample) => self.decode(sample).map(Some),
            None => Ok(None),
        }
    }

    /// The next prediction set, waiting up to `timeout`; `None` when none came.
    ///
    /// # Errors
    /// [`ClientError::Decode`] for a refused payload, [`ClientError::Zenoh`] when the session closed.
    pub fn recv_timeout(&self, timeout: Duration) -> Result<Option<PredictionSet>, ClientError> {
        match self.subscriber.recv_timeout(timeout).map_err(ClientError::zenoh("receive", &self.key))? {
            Some(sample) => self.decode(sample).map(Some),
            None => Ok(None),
        }
    }

    /// The next prediction set and the namespace of the server that sent it, waiting up to
    /// `timeout`; `None` when none came.
    ///
    /// # Errors
    /// As [`Self::recv_timeout`].
    pub fn recv_from_timeout(&self, timeout: Duration) -> Result<Option<(String, PredictionSet)>, ClientError> {
        match self.subscriber.recv_timeout(timeout).map_err(ClientError::zenoh("receive", &self.key))? {
            Some(sample) => {
                let namespace = names::namespace_of(sample.key_expr().as_str()).unwrap_or_default().to_owned();
                self.decode(sample).map(|set| Some((namespace, set)))
            }
            None => Ok(None),
        }
    }

    /// The next prediction set, awaited on any async runtime.
    ///
    /// # Errors
    /// [`ClientError::Decode`] for a refused payload, [`ClientError::Zenoh`] when the session closed.
    pub async fn recv_async(&self) -> Result<PredictionSet, ClientError> {
        let sample = self.subscriber.recv_async().await.map_err(ClientError::zenoh("receive", &self.key))?;
        self.decode(sample)
    }

    /// The zenoh session, for declaring further subscribers or queries on the same connection.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// The metrics reports that answer one query, each with the namespace it came from, as they
    /// arrive within `timeout`.
    fn metrics_replies(
        &self,
        timeout: Duration,
    ) -> Result<impl Iterator<Item = Result<(String, MetricsReport), ClientError>> + '_, ClientError> {
        let replies = self
            .session
            .get(&self.metrics_key)
            .timeout(timeout)
            .wait()
            .map_err(ClientError::zenoh("query", &self.metrics_key))?;
        Ok(std::iter::from_fn(move || replies.recv().ok()).filter_map(|reply| {
            let sample = reply.result().ok()?;
            let namespace = names::namespace_of(sample.key_expr().as_str()).unwrap_or_default().to_owned();
            Some(
                serde_json::from_slice(&sample.payload().to_bytes())
                    .map(|report| (namespace, report))
                    .map_err(|source| ClientError::Metrics { key: self.metrics_key.clone(), source }),
            )
        }))
    }

    /// Asks the server for its metrics, waiting up to `timeout` for the answer.
    ///
    /// # Errors
    /// [`ClientError::Timeout`] when no server answered, [`ClientError::Metrics`] for a reply that
    /// is not a report, [`ClientError::Zenoh`] when the query fails.
    pub fn metrics(&self, timeout: Duration) -> Result<MetricsReport, ClientError> {
        match self.metrics_replies(timeout)?.next() {
            Some(reply) => reply.map(|(_, report)| report),
            None => Err(ClientError::Timeout { key: self.metrics_key.clone(), timeout }),
        }
    }

    /// Asks every server this subscriber's key expression covers for its metrics, and gathers the
    /// replies that arrive within `timeout`, each with its namespace (one per server, for a
    /// subscriber of [`Self::every_namespace`]).
    ///
    /// # Errors
    /// [`ClientError::Metrics`] for a reply that is not a report, [`ClientError::Zenoh`] when the
    /// query fails.
    pub fn metrics_of_every_server(&self, timeout: Duration) -> Result<Vec<(String, MetricsReport)>, ClientError> {
        self.metrics_replies(timeout)?.collect()
    }

    /// Queries the metrics until the server answers or `timeout` passes. Once it has answered, the
    /// server has also seen this subscriber's declaration (zenoh keeps a session's messages in
    /// order), so every set it publishes from then on reaches this subscriber.
    ///
    /// # Errors
    /// [`ClientError::Timeout`] when no server answered in time.
    pub fn wait_for_server(&self, timeout: Duration) -> Result<MetricsReport, ClientError> {
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.metrics(left.min(Duration::from_millis(500))) {
                Ok(report) => return Ok(report),
                Err(error) if Instant::now() >= deadline => return Err(error),
                Err(_) => std::thread::sleep(Duration::from_millis(50)),
            }
        }
    }
}
