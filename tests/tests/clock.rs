//! One bad clock no longer locks a stream out: a frame stamped an hour ahead is refused at once
//! (the server shares perception's clock), and a stream whose frames keep arriving behind its last
//! time starts afresh after a few of them; both are counted.

mod support;

use std::time::Duration;

use cogtraj_client::{PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::{AgentKind, AgentState, now_ns};
use cogtraj_server::RESET_AFTER_BEHIND;

#[test]
fn a_jump_ahead_is_refused_and_a_jump_back_resets_the_stream() {
    let namespace = support::unique_namespace("clock");
    let endpoint = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let mut server = support::start_server(&namespace, &endpoint, &["--model", "constant-velocity"]).unwrap();
    let planner = PlannerSubscriber::new(&namespace).unwrap();
    let mut perception = PerceptionPublisher::new(&namespace, 0).unwrap();
    // Sends one frame stamped `offset_ns` from now; returns whether it was answered.
    let mut send = |offset_ns: i64| -> bool {
        let mut frame = perception.loan().unwrap();
        frame.timestamp_ns = now_ns().saturating_add_signed(offset_ns);
        frame.push(AgentState::new(1, AgentKind::Human).with_position(10.0, 0.0).with_velocity(20.0, 0.0)).unwrap();
        let sequence = frame.send().unwrap();
        let answer = planner.receive_timeout(Duration::from_millis(300)).unwrap();
        answer.is_some_and(|set| set.header().sequence == sequence)
    };
    assert!(send(0) && send(0));
    // An hour ahead: refused, and the next genuine frames are answered at once.
    assert!(!send(3_600_000_000_000));
    assert!(send(0) && send(0));
    // The clock set back a minute for good: refused until the stream restarts from the third.
    let back = -60_000_000_000;
    let answered: Vec<bool> = (0..RESET_AFTER_BEHIND).map(|_| send(back)).collect();
    assert_eq!(answered.iter().filter(|a| !**a).count() as u32, RESET_AFTER_BEHIND - 1, "{answered:?}");
    assert!(answered.last().copied().unwrap_or(false) && send(back), "{answered:?}");

    let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint)).unwrap();
    remote.wait_for_server(Duration::from_secs(10)).unwrap();
    let c = remote.metrics(Duration::from_secs(5)).unwrap().counters;
    assert_eq!((c.frames_clock_ahead, c.frames_time_backwards, c.streams_reset), (1, 2, 1), "{c:?}");
    server.stop();
}
