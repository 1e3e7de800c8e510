//! The ROS 2 output (`[zenoh] ros2 = true`) against an independent CDR implementation: the Python
//! script `client-sdk/python/tests/test_ros2.py` deserialises the server's ROS 2 messages with
//! `rosbags` from the shipped definition (`proto/ros2/cogtraj_msgs`) and compares them with the
//! cogtraj sets of the same frames, checks the RIHS01 type hash against rosbags' and the
//! liveliness tokens' fields. `scripts/setup` installs rosbags in `.venv/python`.

mod support;

use std::process::Command;
use std::time::Duration;

use cogtraj_client::PerceptionPublisher;
use cogtraj_proto::{AgentKind, AgentState};
use support::{ChildGuard, free_port, start_server, unique_namespace};

#[test]
fn ros2_messages_decode_with_rosbags_to_the_same_sets() {
    let root = cogtraj_proto::package_dir!().join("..");
    let python = root.join(".venv/python/bin/python");
    assert!(python.exists(), "{} is missing: run scripts/setup (it makes the Python environment)", python.display());
    let namespace = unique_namespace("ros2");
    let endpoint = format!("tcp/127.0.0.1:{}", free_port().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let config = dir.path().join("server.toml");
    std::fs::write(&config, "[zenoh]\nros2 = true\n").unwrap();
    let flags = ["--model", "constant-velocity", "--features", "--config", config.to_str().unwrap()];
    let _server = start_server(&namespace, &endpoint, &flags).unwrap();

    let mut command = Command::new(&python);
    command
        .arg(root.join("client-sdk/python/tests/test_ros2.py"))
        .env("COGTRAJ_NAMESPACE", &namespace)
        .env("COGTRAJ_ENDPOINT", &endpoint)
        .env("COGTRAJ_FRAMES", "10");
    let mut script = ChildGuard::spawn("python", command).unwrap();
    script.wait_for_line(Duration::from_secs(60), |l| l == "ready").expect("the script subscribed");
    std::thread::sleep(Duration::from_millis(300));
    let mut perception = PerceptionPublisher::new(&namespace, 3).unwrap();
    for k in 0..10 {
        let mut frame = perception.loan().unwrap();
        for id in 0..12 {
            let agent = AgentState::new(id, AgentKind::Human).with_position(15.0 * id as f32 + k as f32, 0.5);
            frame.push(agent.with_velocity(20.0 + id as f32 * 0.1, 0.05).with_lane(id as i32 % 3)).unwrap();
        }
        frame.send().unwrap();
        std::thread::sleep(Duration::from_millis(50));
    }
    let status = script.wait_timeout(Duration::from_secs(60));
    let lines = script.collect_lines(Duration::from_millis(500));
    println!("{}", lines.join("\n"));
    assert!(status.is_some_and(|s| s.success()), "the ROS 2 check failed: {status:?}\n{}", lines.join("\n"));
    assert!(lines.iter().any(|l| l.starts_with("ok: 10 sets")), "{lines:?}");
}
