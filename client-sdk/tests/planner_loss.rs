//! A planner that does not keep up loses the oldest sets from its buffer
//! (`limits.planner_buffer` deep, 16 by default); the loss is
//! counted from the sequence gaps (`PlannerSubscriber::sets_missed`), not silent. The sets come
//! from a stand-in publisher on the predictions service, as the server would send them.

use cogtraj_client::{PlannerSubscriber, services};
use cogtraj_proto::{PredictionHeader, TargetPrediction};

#[test]
fn sets_overwritten_in_the_planners_buffer_are_counted() {
    let ns = format!("planner-loss-{}", std::process::id());
    let planner = PlannerSubscriber::new(&ns).unwrap();
    let node = services::node("stand-in-server").unwrap();
    let publisher = services::predictions(&node, &ns, services::Opening::Join)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(1)
        .create()
        .unwrap();
    let send = |stream: u32, sequence: u64| {
        let mut sample = publisher.loan_slice_uninit(1).unwrap();
        *sample.user_header_mut() =
            PredictionHeader { stream_id: stream, sequence, target_count: 1, ..PredictionHeader::default() };
        let sample = sample.write_from_fn(|_| TargetPrediction::default());
        sample.send().unwrap();
    };
    send(0, 0);
    assert_eq!(planner.receive().unwrap().map(|s| s.header().sequence), Some(0));
    // 40 sets while the planner is busy: its buffer keeps the last 16.
    let depth = services::ServiceLimits::default().planner_buffer as u64;
    assert_eq!(depth, 16);
    for sequence in 1..=40 {
        send(0, sequence);
    }
    let mut received = Vec::new();
    while let Some(s) = planner.receive().unwrap() {
        received.push(s.header().sequence);
    }
    assert_eq!(received, (41 - depth..=40).collect::<Vec<_>>());
    assert_eq!(planner.sets_missed(), 40 - depth, "1 + 16 received, 24 overwritten, of 41");
    // A stream that starts again from 0 is not a loss; another stream counts on its own.
    send(0, 0);
    send(7, 5);
    send(7, 9);
    while planner.receive().unwrap().is_some() {}
    assert_eq!(planner.sets_missed(), 40 - depth + 3);
}
