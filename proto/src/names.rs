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
//!
//! One zenoh key expression covers every namespace: `cogtraj/*/predictions` (the sets of every
//! server), `cogtraj/*/metrics` (one reply per server); [`EVERY_NAMESPACE`] is that `*`.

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

/// The zenoh wildcard that stands for every namespace in a key expression (never a namespace).
pub const EVERY_NAMESPACE: &str = "*";

/// The namespace of a key `cogtraj/<namespace>/...`, if it is one.
pub fn namespace_of(key: &str) -> Option<&str> {
    let rest = key.strip_prefix("cogtraj/")?;
    let (namespace, _) = rest.split_once('/')?;
    is_valid_namespace(namespace).then_some(namespace)
}

/// Whether a namespace is usable in both an iceoryx2 service name and a zenoh key expression:
/// 1 to 64 characters of ASCII letters, digits, `-` and `_`.
pub fn is_valid_namespace(namespace: &str) -> bool {
    (1..=64).contains(&namespace.len())
        && namespace.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_namespace_of_a_key_is_found() {
        assert_eq!(namespace_of(&predictions_service("car-1")), Some("car-1"));
        assert_eq!(namespace_of(&metrics_key("b")), Some("b"));
        for key in ["cogtraj/", "cogtraj/a", "other/a/predictions", "cogtraj/*/metrics", "cogtraj//metrics"] {
            assert_eq!(namespace_of(key), None, "{key}");
        }
    }
}
