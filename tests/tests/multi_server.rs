//! Several servers, one consumer: two servers each serve their own namespace, one remote
//! subscriber takes both with one key expression (`cogtraj/*/predictions`) and asks both for
//! their metrics with one query; a perception stream moved from one server to the other reaches
//! the consumer with a gap of about one frame period (bounded below, printed with `--nocapture`).

mod support;

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use cogtraj_client::{PerceptionPublisher, RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::{AgentKind, AgentState};

const FRAMES: u64 = 40;
const PERIOD: Duration = Duration::from_millis(20);
const STREAM: u32 = 7;

fn send(perception: &mut PerceptionPublisher, k: u64) {
    let mut frame = perception.loan().unwrap();
    for id in 0..10 {
        let x = 10.0 * id as f32 + 0.4 * k as f32;
        frame.push(AgentState::new(id, AgentKind::Human).with_position(x, 0.0).with_velocity(20.0, 0.0)).unwrap();
    }
    frame.send().unwrap();
}

#[test]
fn one_consumer_follows_a_stream_moved_between_two_servers() {
    let (a, b) = (support::unique_namespace("server-a"), support::unique_namespace("server-b"));
    let at_a = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let at_b = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let flags = ["--model", "constant-velocity"];
    let _server_a = support::start_server(&a, &at_a, &flags).unwrap();
    let _server_b = support::start_server(&b, &at_b, &flags).unwrap();

    let consumer = RemoteSubscriber::every_namespace(&ZenohEndpoints {
        connect: vec![at_a.clone(), at_b.clone()],
        ..ZenohEndpoints::default()
    })
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while consumer.metrics_of_every_server(Duration::from_millis(500)).unwrap().len() < 2 {
        assert!(Instant::now() < deadline, "both servers answer one query");
    }

    // Perception sends stream 7 to server A, then moves it to server B (its publisher there is
    // opened beforehand, as a planned move would).
    let (a2, b2) = (a.clone(), b.clone());
    let perception = std::thread::spawn(move || {
        let mut to_a = PerceptionPublisher::new(&a2, STREAM).unwrap();
        let mut to_b = PerceptionPublisher::new(&b2, STREAM).unwrap();
        for k in 0..2 * FRAMES {
            send(if k < FRAMES { &mut to_a } else { &mut to_b }, k);
            std::thread::sleep(PERIOD);
        }
    });
    let mut arrivals: BTreeMap<String, Vec<Instant>> = BTreeMap::new();
    while let Some((namespace, set)) = consumer.recv_from_timeout(Duration::from_secs(2)).unwrap() {
        assert_eq!(set.header.stream_id, STREAM);
        arrivals.entry(namespace).or_default().push(Instant::now());
        if arrivals.values().map(Vec::len).sum::<usize>() as u64 == 2 * FRAMES {
            break;
        }
    }
    perception.join().unwrap();
    let (from_a, from_b) = (&arrivals[&a], &arrivals[&b]);
    assert_eq!(
        (from_a.len() as u64, from_b.len() as u64),
        (FRAMES, FRAMES),
        "every set, from the server it was sent to"
    );
    let gap = from_b[0].duration_since(from_a[FRAMES as usize - 1]);
    let steady: Vec<Duration> = from_a.windows(2).map(|w| w[1].duration_since(w[0])).collect();
    let typical = steady.iter().sum::<Duration>() / steady.len() as u32;
    println!(
        "stream moved between servers: gap {:.1} ms at the consumer (mean interval before it {:.1} ms)",
        gap.as_secs_f64() * 1e3,
        typical.as_secs_f64() * 1e3
    );
    assert!(gap < Duration::from_millis(500), "the move's gap {gap:?} is bounded");

    let reports = consumer.metrics_of_every_server(Duration::from_secs(2)).unwrap();
    let answered: BTreeMap<String, u64> =
        reports.into_iter().map(|(namespace, report)| (namespace, report.counters.frames_answered)).collect();
    assert_eq!(answered, BTreeMap::from([(a, FRAMES), (b, FRAMES)]), "every server's metrics from one query");
}
