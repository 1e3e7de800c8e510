//! [`ClientError`]: everything that can go wrong in the SDK.

use std::error::Error;

/// A boxed cause from iceoryx2 or zenoh.
pub type Cause = Box<dyn Error + Send + Sync + 'static>;

/// Why an SDK call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// The namespace cannot be used in service names and key expressions.
    #[error("invalid namespace {0:?}: use 1 to 64 ASCII letters, digits, '-' or '_'")]
    InvalidNamespace(String),
    /// An iceoryx2 operation failed.
    #[error("iceoryx2 could not {op} on service {service:?}: {source}")]
    Ipc {
        /// What was attempted (for example "open the service", "loan a sample").
        op: &'static str,
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        source: Cause,
    },
    /// A shared-memory service already has as many ports of a kind as it allows.
    #[error(
        "service {service:?} allows at most {limit} {ports}, all taken: its creator sets the limit \
         (the server's config key `{key}`)"
    )]
    Limit {
        /// The service's name.
        service: String,
        /// Which ports: "perception publishers", "subscribers".
        ports: &'static str,
        /// How many it allows.
        limit: usize,
        /// The server config key that sets it.
        key: &'static str,
    },
    /// A shared-memory service exists with a smaller limit than this participant requires: an
    /// earlier process created it with other settings.
    #[error(
        "service {service:?} exists with room for {existing} where {required} are required (config key \
         `{setting}`): another process created it first with other limits; stop every process on this \
         namespace, or give them all the same limits"
    )]
    Settings {
        /// The service's name.
        service: String,
        /// The server config key of the setting that differs.
        setting: &'static str,
        /// What the existing service offers.
        existing: usize,
        /// What was required.
        required: usize,
    },
    /// A zenoh operation failed.
    #[error("zenoh could not {op} on {key:?}: {source}")]
    Zenoh {
        /// What was attempted.
        op: &'static str,
        /// The key expression or endpoint involved.
        key: String,
        /// zenoh's error.
        source: Cause,
    },
    /// The zenoh security settings are inconsistent.
    #[error("zenoh security settings: {0}")]
    Security(#[from] crate::SecurityError),
    /// A remote payload was refused by the codec.
    #[error("refused a payload on {key:?}: {source}")]
    Decode {
        /// The key expression it arrived on.
        key: String,
        /// What was wrong with it.
        source: cogtraj_proto::codec::DecodeError,
    },
    /// The server's metrics reply was not a metrics report.
    #[error("the metrics reply on {key:?} is not a metrics report: {source}")]
    Metrics {
        /// The metrics key expression.
        key: String,
        /// The JSON error.
        source: serde_json::Error,
    },
    /// A blocking call gave up.
    #[error("no answer on {key:?} within {timeout:?}")]
    Timeout {
        /// What was waited for.
        key: String,
        /// How long.
        timeout: std::time::Duration,
    },
}

impl ClientError {
    /// A mapper from an iceoryx2 error to [`ClientError::Ipc`] for `op` on `service`, for
    /// `map_err`.
    pub fn ipc<E: Error + Send + Sync + 'static>(op: &'static str, service: &str) -> impl FnOnce(E) -> Self {
        move |e| Self::Ipc { op, service: service.to_owned(), source: Box::new(e) }
    }

    /// [`ClientError::Limit`] on `service`: its `limit` of `ports` (set by `key`) are taken.
    pub fn limit(service: &str, ports: &'static str, limit: usize, key: &'static str) -> Self {
        Self::Limit { service: service.to_owned(), ports, limit, key }
    }

    /// A mapper from a zenoh error to [`ClientError::Zenoh`] for `op` on `key`, for `map_err`.
    pub fn zenoh(op: &'static str, key: &str) -> impl FnOnce(zenoh::Error) -> Self {
        move |e| Self::Zenoh { op, key: key.to_owned(), source: e }
    }
}

pub(crate) fn checked_namespace(namespace: &str) -> Result<&str, ClientError> {
    if cogtraj_proto::names::is_valid_namespace(namespace) {
        Ok(namespace)
    } else {
        Err(ClientError::InvalidNamespace(namespace.to_owned()))
    }
}
