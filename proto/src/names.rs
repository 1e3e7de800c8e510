//! Names of the services and key expressions of one cogtraj namespace.
//!
//! A namespace separates deployments (vehicles, test runs) that share a machine or a zenoh
//! network. Within it:
//!
//! | what | iceoryx2 service / zenoh key |
//! | --- | --- |
//! | agent frames in | `cogtraj/<namespace>/agents` (publish-subscribe and event) |
//! | predictions out (shared memory) | `cogtraj/<namespace>/predictions` (publish-subscribe and event) |
//! | predictions out (zenoh) | `cogtraj/<namespace>/predictions` |
//! | metrics (zenoh queryable) | `cogtraj/<namespace>/metrics` |

/// The namespace used when none is configured.
pub const DEFAULT_NAMESPACE: &str = "default";

/// Service carrying agent frames from perception to the server.
pub fn agents_service(namespace: &str) -> String {
    format!("cogtraj/{namespace}/agents")
}

/// Service (and zenoh key) carrying prediction sets from the server.
pub fn predictions_service(namespace: &str) -> String {
    format!("cogtraj/{namespace}/predictions")
}

/// Zenoh key of the server's metrics queryable.
pub fn metrics_key(namespace: &str) -> String {
    format!("cogtraj/{namespace}/metrics")
}

/// Whether a namespace is usable in both an iceoryx2 service name and a zenoh key expression:
/// 1 to 64 characters of ASCII letters, digits, `-` and `_`.
pub fn is_valid_namespace(namespace: &str) -> bool {
    (1..=64).contains(&namespace.len())
        && namespace.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}
