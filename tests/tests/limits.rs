//! The server's `[limits]` configure its shared-memory services: a server configured for 12
//! perception publishers admits 12 and refuses the 13th naming the key; one configured for 2
//! subscribers refuses a third planner; and a server that needs more than a service a client
//! created first (with the default limits) offers stops at start, naming the key.

mod support;

use std::process::Command;
use std::time::Duration;

use cogtraj_client::{ClientError, PerceptionPublisher, PlannerSubscriber};
use support::ChildGuard;

/// A config file with `body`, in a directory of the test's own; removed with the returned guard.
fn config_file(body: &str) -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("server.toml");
    std::fs::write(&path, body).unwrap();
    (dir, path)
}

fn endpoint() -> String {
    format!("tcp/127.0.0.1:{}", support::free_port().unwrap())
}

#[test]
fn a_server_configured_for_more_publishers_admits_them_and_names_the_key_beyond() {
    let namespace = support::unique_namespace("limits-pub");
    let (_dir, config) = config_file("[limits]\nperception_publishers = 12\n");
    let config = config.to_str().unwrap();
    let _server =
        support::start_server(&namespace, &endpoint(), &["--model", "constant-velocity", "--config", config]).unwrap();
    let publishers: Vec<PerceptionPublisher> =
        (0..12).map(|stream| PerceptionPublisher::new(&namespace, stream).expect("within the limit")).collect();
    assert_eq!(publishers.len(), 12, "more than the default 8");
    let err = PerceptionPublisher::new(&namespace, 99).err().expect("the 13th is refused");
    assert!(matches!(err, ClientError::Limit { limit: 12, key: "limits.perception_publishers", .. }), "{err}");
}

#[test]
fn a_server_configured_for_fewer_subscribers_refuses_the_next_planner_naming_the_key() {
    let namespace = support::unique_namespace("limits-sub");
    let (_dir, config) = config_file("[limits]\nsubscribers = 2\nplanner_buffer = 3\n");
    let config = config.to_str().unwrap();
    let _server =
        support::start_server(&namespace, &endpoint(), &["--model", "constant-velocity", "--config", config]).unwrap();
    let _planners = [PlannerSubscriber::new(&namespace).unwrap(), PlannerSubscriber::new(&namespace).unwrap()];
    let err = PlannerSubscriber::new(&namespace).err().expect("the third planner is refused");
    assert!(matches!(err, ClientError::Limit { limit: 2, key: "limits.subscribers", .. }), "{err}");
}

#[test]
fn a_server_that_needs_more_than_a_clients_service_offers_stops_naming_the_key() {
    let namespace = support::unique_namespace("limits-first");
    // A perception process starts first and creates the service with the default limits (8).
    let _early = PerceptionPublisher::new(&namespace, 0).unwrap();
    let (dir, config) = config_file("[limits]\nperception_publishers = 12\n");
    let log = dir.path().join("stderr.log");
    let mut command = Command::new(env!("CARGO_BIN_EXE_server-under-test"));
    command.args(["serve", "--namespace", &namespace, "--zenoh-listen", &endpoint(), "--model", "constant-velocity"]);
    command.args(["--config", config.to_str().unwrap()]).stderr(std::fs::File::create(&log).unwrap());
    let mut server = ChildGuard::spawn("server", command).unwrap();
    let status = server.wait_timeout(Duration::from_secs(30)).expect("the server stops by itself");
    assert!(!status.success());
    let stderr = std::fs::read_to_string(&log).unwrap();
    assert!(stderr.contains("limits.perception_publishers") && stderr.contains("room for 8 where 12"), "{stderr}");
}
