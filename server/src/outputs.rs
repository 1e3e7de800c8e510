//! [`Outputs`]: publication of prediction sets over shared memory and zenoh.

use cogtraj_client::services::{Opening, ServiceLimits};
use cogtraj_client::{ClientError, ZenohEndpoints, services};
use cogtraj_proto::{PredictionHeader, PredictionSetView, TargetPrediction, codec, names, ros2};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::sample_mut::SampleMut;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::ServerError;

/// Why one prediction set was not (fully) published.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// Shared memory refused the set.
    #[error(transparent)]
    SharedMemory(#[from] ClientError),
    /// The zenoh thread is more than a few sets behind: this set is dropped for zenoh.
    #[error("zenoh publication on {key:?} is behind; the set was dropped for remote subscribers")]
    ZenohBehind {
        /// The key (shared, so that reporting a set dropped on the frame loop allocates nothing).
        key: std::sync::Arc<str>,
    },
    /// The zenoh thread has stopped.
    #[error("the zenoh publishing thread for {key:?} has stopped")]
    ZenohStopped {
        /// The key.
        key: std::sync::Arc<str>,
    },
}

/// Sets copied on the frame loop wait here for the zenoh thread; when it lags this far behind,
/// new sets are dropped (as zenoh's own congestion control would) rather than stalling the loop.
const ZENOH_QUEUE: usize = 4;

/// A set on its way to zenoh: copied out of the loaned sample (which the shared-memory send
/// gives away) so that the zenoh thread encodes it after the local planner has it.
struct PendingSet {
    header: PredictionHeader,
    targets: Vec<TargetPrediction>,
}

impl PendingSet {
    /// An empty copy with room for the largest set, so that copying never grows it.
    fn with_room() -> Self {
        PendingSet { header: PredictionHeader::default(), targets: Vec::with_capacity(services::MAX_TARGETS) }
    }
}

/// The zenoh side: the frame loop copies each set (a memory copy, a fraction of the time
/// encoding takes: `cargo bench -p cogtraj-perf --bench codec`) and hands it to a thread that
/// encodes and puts it, so neither the encoding nor a put (about 180 us for a 40-target set on
/// loopback, most of it in zenoh's transmission path) delays the shared-memory set or the next
/// frame. The copies go back to the frame loop once put, so after the first few sets the frame
/// loop allocates nothing for zenoh (zenoh's own copy is made on the publishing thread).
///
/// Every set is handed over, whether or not a remote subscriber matches the key: a publisher in
/// zenoh client mode learns of the subscribers behind its router later than they can query the
/// server, and skipping sets until then lost the first ones (`tests/tests/routed.rs`).
struct ZenohOutput {
    key: std::sync::Arc<str>,
    queue: Option<std::sync::mpsc::SyncSender<PendingSet>>,
    /// The copies to fill, shared with the zenoh thread, which returns each after its put.
    free: Pool,
    worker: Option<std::thread::JoinHandle<()>>,
}

/// Copies of sets: one per queue slot, one being put, one being filled.
const ZENOH_BUFFERS: usize = ZENOH_QUEUE + 2;

/// The copies of sets the frame loop fills and the zenoh thread puts, at most
/// [`ZENOH_BUFFERS`]: last in, first out, so that the frame loop fills the copy put last, whose
/// memory is the likeliest to be in the caches still. (Taken in turn, each copy sat unused for
/// five frames, and copying 64 targets into it took about 45 us, as fast as memory answers.)
#[derive(Clone)]
struct Pool(std::sync::Arc<std::sync::Mutex<Vec<PendingSet>>>);

impl Pool {
    /// A full pool.
    fn new() -> Self {
        Pool(std::sync::Arc::new(std::sync::Mutex::new((0..ZENOH_BUFFERS).map(|_| PendingSet::with_room()).collect())))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<PendingSet>> {
        self.0.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// The copy put last, or a new one while the zenoh thread holds them all.
    fn take(&self) -> PendingSet {
        self.lock().pop().unwrap_or_else(PendingSet::with_room)
    }

    /// Returns a copy; a full pool drops it.
    fn give_back(&self, set: PendingSet) {
        let mut free = self.lock();
        if free.len() < ZENOH_BUFFERS {
            free.push(set);
        }
    }
}

/// The optional ROS 2 output: each set again as a `cogtraj_msgs/msg/PredictionSet` in CDR, on
/// the key and with the attachment and liveliness tokens `rmw_zenoh` uses
/// ([`cogtraj_proto::ros2`]), so ROS 2 nodes on zenoh subscribe with no bridge.
struct Ros2Output {
    publisher: zenoh::pubsub::Publisher<'static>,
    /// The node's and the publisher's liveliness tokens: declared while the output lives.
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
    /// The publisher's GID in the attachment: the session's id.
    gid: [u8; 16],
    /// The CDR of the set being put, reused.
    cdr: Vec<u8>,
}

impl Ros2Output {
    /// Declares the ROS 2 publisher of the namespace's predictions on `session`, in `domain`.
    fn declare(session: &zenoh::Session, namespace: &str, domain: u32) -> Result<Self, ServerError> {
        let topic = format!("/{}", names::predictions_service(namespace));
        let key = ros2::topic_key(domain, &topic);
        let zid = session.zid();
        let declare_error = |key: &str| {
            let key = key.to_owned();
            move |source| ServerError::Zenoh { op: "declare the ROS 2 output", key, source }
        };
        let mut tokens = Vec::new();
        for token in ros2::liveliness_tokens(domain, &zid.to_string(), "cogtraj_server", &topic) {
            tokens.push(session.liveliness().declare_token(token.clone()).wait().map_err(declare_error(&token))?);
        }
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .wait()
            .map_err(declare_error(&key))?;
        Ok(Self { publisher, _tokens: tokens, gid: zid.to_le_bytes(), cdr: Vec::new() })
    }

    /// Puts the set that `bincode` holds (the zenoh envelope just put) as CDR.
    fn put(&mut self, bincode: &[u8]) {
        // The bytes are the server's own encoding, so this cannot fail short of a bug; say so if
        // it does rather than drop the message quietly.
        let set = match codec::decode_prediction_set(bincode) {
            Ok(set) => set,
            Err(error) => {
                tracing::error!(key = %self.publisher.key_expr(), %error, "ROS 2 output could not read back a set");
                return;
            }
        };
        ros2::encode_cdr(set.view(), &mut self.cdr);
        let h = &set.header;
        let attachment = ros2::attachment(h.sequence as i64, h.published_at_ns as i64, &self.gid);
        if let Err(error) = self.publisher.put(self.cdr.as_slice()).attachment(attachment.as_slice()).wait() {
            tracing::warn!(key = %self.publisher.key_expr(), %error, "ROS 2 put failed");
        }
    }
}

impl ZenohOutput {
    fn spawn(
        key: String,
        publisher: zenoh::pubsub::Publisher<'static>,
        mut ros2: Option<Ros2Output>,
    ) -> Result<Self, ServerError> {
        let (queue, sets) = std::sync::mpsc::sync_channel::<PendingSet>(ZENOH_QUEUE);
        let free = Pool::new();
        let worker_free = free.clone();
        let worker_key = key.clone();
        let worker = std::thread::Builder::new()
            .name("zenoh-publish".into())
            .spawn(move || {
                // Sized for the largest set, so encoding never grows it.
                let mut bytes = Vec::with_capacity(codec::prediction_set_capacity(services::MAX_TARGETS));
                for set in sets {
                    let view = PredictionSetView { header: &set.header, targets: &set.targets };
                    codec::encode_prediction_set_into(view, &mut bytes);
                    if let Err(error) = publisher.put(bytes.as_slice()).wait() {
                        tracing::warn!(key = %worker_key, %error, "zenoh put failed");
                    }
                    if let Some(ros2) = ros2.as_mut() {
                        ros2.put(&bytes);
                    }
                    worker_free.give_back(set);
                }
            })
            .map_err(|e| ServerError::Wait(format!("cannot start the zenoh publishing thread: {e}")))?;
        Ok(Self { key: key.into(), queue: Some(queue), free, worker: Some(worker) })
    }

    /// A copy of the set for the zenoh thread, in a returned buffer or a new one while the pool
    /// fills.
    fn copy(&self, header: &PredictionHeader, targets: &[TargetPrediction]) -> PendingSet {
        let mut set = self.free.take();
        set.header = *header;
        set.targets.clear();
        set.targets.extend_from_slice(targets);
        set
    }
}

impl Drop for ZenohOutput {
    fn drop(&mut self) {
        // Closing the queue ends the thread once it has sent what is queued.
        self.queue.take();
        if let Some(worker) = self.worker.take() {
            let _ = worker.join();
        }
    }
}

/// The server's publishers: iceoryx2 first (the local planner is the most latency-critical
/// consumer), then zenoh.
pub struct Outputs {
    service: String,
    publisher: Publisher<ipc::Service, [TargetPrediction], PredictionHeader>,
    notifier: Notifier<ipc::Service>,
    zenoh: Option<ZenohOutput>,
}

impl Outputs {
    /// Opens the prediction services of `namespace` on `node` with at least `limits`, and (with
    /// `ros2_domain`, a ROS 2 publisher in that domain besides) a zenoh publisher on `session`
    /// when given.
    ///
    /// # Errors
    /// [`ServerError`] when a service or the zenoh publisher cannot be created.
    pub fn new(
        node: &Node<ipc::Service>,
        namespace: &str,
        limits: &ServiceLimits,
        session: Option<&zenoh::Session>,
        ros2_domain: Option<u32>,
    ) -> Result<Self, ServerError> {
        let service = names::predictions_service(namespace);
        let publisher = services::predictions(node, namespace, Opening::Require(limits))?
            .publisher_builder()
            .initial_max_slice_len(services::MAX_TARGETS)
            .create()
            .map_err(ClientError::ipc("create a publisher", &service))?;
        let notifier = services::notifier(node, &service, Opening::Require(limits))?;
        let zenoh = match session {
            Some(session) => {
                let key = service.clone();
                // Express: send at once instead of batching; Drop: a slow remote subscriber never
                // stalls the frame loop, it loses sets instead.
                let publisher = session
                    .declare_publisher(key.clone())
                    .congestion_control(CongestionControl::Drop)
                    .express(true)
                    .wait()
                    .map_err(|source| ServerError::Zenoh { op: "declare the publisher", key: key.clone(), source })?;
                let ros2 = ros2_domain.map(|domain| Ros2Output::declare(session, namespace, domain)).transpose()?;
                Some(ZenohOutput::spawn(key, publisher, ros2)?)
            }
            None => None,
        };
        Ok(Self { service, publisher, notifier, zenoh })
    }

    /// Loans a prediction set of `targets` slots in shared memory (default values), for the
    /// predictor to write in place; [`Outputs::send`] publishes it.
    ///
    /// # Errors
    /// [`PublishError::SharedMemory`] when no sample can be loaned (every one is held by slow
    /// subscribers, say).
    pub fn loan(&self, targets: usize) -> Result<PredictionLoan, PublishError> {
        let sample =
            self.publisher.loan_slice(targets).map_err(ClientError::ipc("loan a prediction set", &self.service))?;
        Ok(PredictionLoan(sample))
    }

    /// Publishes a loaned set, written in place: its header set, copied for zenoh, sent over
    /// shared memory and announced, then handed to the zenoh thread (which encodes it: the local
    /// planner does not wait for that).
    ///
    /// # Errors
    /// The first [`PublishError`]; shared memory failing does not keep zenoh from sending.
    pub fn send(&self, mut loan: PredictionLoan, header: &PredictionHeader) -> Result<(), PublishError> {
        *loan.0.user_header_mut() = *header;
        // Copied before sending, since the send gives the sample away.
        let remote = self.zenoh.as_ref().map(|z| z.copy(header, loan.0.payload()));
        let shm =
            loan.0.send().map_err(ClientError::ipc("send a prediction set", &self.service)).map_err(PublishError::from);
        let shm = shm.and_then(|_| {
            self.notifier.notify().map_err(ClientError::ipc("notify a prediction set", &self.service))?;
            Ok(())
        });
        shm.and(remote.map_or(Ok(()), |set| self.to_zenoh(set)))
    }

    /// Sends one prediction set from the server's own buffer to zenoh alone: what goes out
    /// when no shared-memory sample could be loaned for it.
    ///
    /// # Errors
    /// [`PublishError::ZenohBehind`] or [`PublishError::ZenohStopped`].
    pub fn publish_remote(&self, header: &PredictionHeader, targets: &[TargetPrediction]) -> Result<(), PublishError> {
        self.zenoh.as_ref().map(|z| z.copy(header, targets)).map_or(Ok(()), |set| self.to_zenoh(set))
    }

    fn to_zenoh(&self, set: PendingSet) -> Result<(), PublishError> {
        match &self.zenoh {
            Some(z) => match z.queue.as_ref().map(|q| q.try_send(set)) {
                Some(Ok(())) => Ok(()),
                Some(Err(std::sync::mpsc::TrySendError::Full(set))) => {
                    z.free.give_back(set);
                    Err(PublishError::ZenohBehind { key: z.key.clone() })
                }
                _ => Err(PublishError::ZenohStopped { key: z.key.clone() }),
            },
            None => Ok(()),
        }
    }
}

/// A prediction set loaned in shared memory, written in place by the predictor.
pub struct PredictionLoan(SampleMut<ipc::Service, [TargetPrediction], PredictionHeader>);

impl PredictionLoan {
    /// The target slots, `[targets]`.
    pub fn targets(&mut self) -> &mut [TargetPrediction] {
        self.0.payload_mut()
    }
}

/// Opens the server's zenoh session.
///
/// # Errors
/// [`ServerError::Client`] when the session cannot be opened (a listen endpoint taken, say).
pub fn open_session(endpoints: &ZenohEndpoints) -> Result<zenoh::Session, ServerError> {
    Ok(endpoints.open()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pool hands out the copy returned last (the one likeliest to be in the caches), and
    /// keeps at most `ZENOH_BUFFERS` copies.
    #[test]
    fn the_pool_hands_out_the_copy_put_last() {
        let pool = Pool::new();
        let mut set = pool.take();
        set.header.sequence = 7;
        pool.give_back(set);
        assert_eq!(pool.take().header.sequence, 7);
        for _ in 0..2 * ZENOH_BUFFERS {
            pool.give_back(PendingSet::with_room());
        }
        assert_eq!(pool.lock().len(), ZENOH_BUFFERS);
    }
}
