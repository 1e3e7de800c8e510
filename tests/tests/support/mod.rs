//! Helpers of the multi-process tests: unique names, free ports, starting the participants.
//!
//! Every participant runs as its own process: the server (`server-under-test`, the real command
//! line), and `testbed perception | planner | listener`. Each is wrapped in a
//! [`ChildGuard`](cogtraj_server::process::ChildGuard), so it is stopped (SIGTERM, then SIGKILL)
//! when the test ends, also when it fails.
#![allow(dead_code)] // each test file uses its own subset

use std::process::Command;
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

use anyhow::Context;
pub use cogtraj_server::process::ChildGuard;
#[allow(unused_imports)] // each test file uses its own subset
pub use cogtraj_server::process::free_port;

/// A namespace no other test (in this or another process) uses: `t-<pid>-<n>-<label>`.
pub fn unique_namespace(label: &str) -> String {
    static NEXT: AtomicU32 = AtomicU32::new(0);
    // Relaxed: only uniqueness of the returned numbers matters.
    let n = NEXT.fetch_add(1, Ordering::Relaxed);
    format!("t-{}-{n}-{label}", std::process::id())
}

/// Starts the server on `namespace`, zenoh listening on `endpoint`, plus `extra` flags, and
/// waits for its `ready` line.
///
/// # Errors
/// When it cannot start or does not report ready within 30 s.
pub fn start_server(namespace: &str, endpoint: &str, extra: &[&str]) -> anyhow::Result<ChildGuard> {
    let mut command = Command::new(env!("CARGO_BIN_EXE_server-under-test"));
    command.args(["serve", "--namespace", namespace, "--zenoh-listen", endpoint, "--log-interval-s", "0"]);
    command.args(extra);
    let server = ChildGuard::spawn("server", command)?;
    server
        .wait_for_line(Duration::from_secs(30), |l| l.starts_with("ready"))
        .context("the server did not report ready")?;
    Ok(server)
}

/// Starts `testbed <role> <args>`; when `wait_ready`, waits for its `ready` line.
///
/// # Errors
/// When it cannot start or does not report ready within 30 s.
pub fn start_testbed(role: &str, args: &[&str], wait_ready: bool) -> anyhow::Result<ChildGuard> {
    let mut command = Command::new(env!("CARGO_BIN_EXE_testbed"));
    command.arg(role).args(args);
    let child = ChildGuard::spawn(role, command)?;
    if wait_ready {
        child
            .wait_for_line(Duration::from_secs(30), |l| l == "ready")
            .with_context(|| format!("the {role} did not report ready"))?;
    }
    Ok(child)
}

/// Names of the iceoryx2 services that exist now and belong to `namespace`.
pub fn services_of(namespace: &str) -> Vec<String> {
    use iceoryx2::prelude::*;
    let prefix = format!("cogtraj/{namespace}/");
    let mut found = Vec::new();
    let _ = ipc::Service::list(iceoryx2::config::Config::global_config(), |service| {
        let name = service.static_details.name().to_string();
        if name.starts_with(&prefix) {
            found.push(name);
        }
        CallbackProgression::Continue
    });
    found
}
