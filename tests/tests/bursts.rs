//! Nothing is lost without being counted: frames that a burst overwrites in the server's
//! shared-memory buffer show up as `frames_missed`, so received plus missed is what perception
//! sent; a burst that fits the buffer loses nothing.

mod support;

use std::time::Duration;

use cogtraj_client::{PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::metrics::Counters;
use cogtraj_proto::{AgentKind, AgentState};

/// Sends one frame and waits for its answer (the stream's first frame sets its baseline), then
/// `bursts` bursts of `size` frames back to back; returns the server's counters.
fn burst(label: &str, server_flags: &[&str], bursts: usize, size: usize) -> Counters {
    let namespace = support::unique_namespace(label);
    let endpoint = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let mut flags = vec!["--model", "constant-velocity"];
    flags.extend_from_slice(server_flags);
    let mut server = support::start_server(&namespace, &endpoint, &flags).unwrap();
    let planner = PlannerSubscriber::new(&namespace).unwrap();
    let mut perception = PerceptionPublisher::new(&namespace, 3).unwrap();
    let send = |perception: &mut PerceptionPublisher| {
        let mut frame = perception.loan().unwrap();
        for id in 0..40 {
            let agent = AgentState::new(id, AgentKind::Human).with_position(10.0 * id as f32, 0.0);
            frame.push(agent.with_velocity(20.0, 0.0)).unwrap();
        }
        frame.send().unwrap();
    };
    send(&mut perception);
    planner.receive_timeout(Duration::from_secs(5)).unwrap().expect("the first frame is answered");
    for _ in 0..bursts {
        for _ in 0..size {
            send(&mut perception);
        }
        // The next burst only after the server has answered this one (its answers stop coming),
        // so a server slowed down by other tests never holds two bursts at once.
        while planner.receive_timeout(Duration::from_millis(300)).unwrap().is_some() {}
    }
    let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint)).unwrap();
    remote.wait_for_server(Duration::from_secs(10)).unwrap();
    let counters = remote.metrics(Duration::from_secs(5)).unwrap().counters;
    server.stop();
    counters
}

#[test]
fn frames_a_burst_overwrites_are_counted_as_missed() {
    let (bursts, size) = (3, 100);
    let c = burst("burst-overflow", &["--frame-buffer", "2"], bursts, size);
    eprintln!("received {}, missed {}", c.frames_received, c.frames_missed);
    assert_eq!(c.frames_received + c.frames_missed, 1 + (bursts * size) as u64, "{c:?}");
    assert_eq!(c.frames_answered, c.frames_received, "{c:?}");
}

#[test]
fn a_burst_that_fits_the_buffer_loses_nothing() {
    let (bursts, size) = (3, 16);
    let c = burst("burst-fits", &[], bursts, size);
    assert_eq!((c.frames_received, c.frames_missed), (1 + (bursts * size) as u64, 0), "{c:?}");
}
