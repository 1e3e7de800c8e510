//! The Python clients (`client-sdk/python`) against the real server: the test script opens the
//! iceoryx2 services from Python before the server starts, publishes frames from Python and
//! reads the sets back in Python over shared memory and zenoh (`client-sdk/python/tests`).
//! `scripts/setup` makes the virtual environment `.venv/python` with the pinned packages.

mod support;

use std::process::Command;

use std::time::Duration;

use support::{ChildGuard, free_port, unique_namespace};

#[test]
fn python_clients_publish_and_receive_through_the_server() {
    let root = cogtraj_proto::package_dir!().join("..");
    let python = root.join(".venv/python/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup (it makes the Python environment)", python.display());
    let namespace = unique_namespace("python");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let mut command = Command::new(&python);
    command
        .arg(root.join("client-sdk/python/tests/test_clients.py"))
        .env("COGTRAJ_NAMESPACE", &namespace)
        .env("COGTRAJ_ENDPOINT", &endpoint)
        .env("COGTRAJ_SERVER", env!("CARGO_BIN_EXE_server-under-test"));
    // Stopped (with the server it started, which dies with it) if the test fails or hangs.
    let mut script = ChildGuard::spawn("python", command).unwrap();
    let status = script.wait_timeout(Duration::from_secs(120));
    let lines = script.collect_lines(Duration::from_millis(500));
    println!("{}", lines.join("\n"));
    assert!(status.is_some_and(|s| s.success()), "the Python clients failed: {status:?}\n{}", lines.join("\n"));
    assert!(lines.iter().any(|l| l.starts_with("ok: 30 frames")), "{lines:?}");
    assert!(support::services_of(&namespace).is_empty(), "services left behind");
}
