//! A remote subscriber counts the sets it never saw (zenoh drops them rather than stall the
//! server, which cannot see that) from the sequence gaps of each stream
//! (`RemoteSubscriber::sets_missed`). The sets come from a stand-in server's session.

use std::time::Duration;

use cogtraj_client::{RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::{PredictionSet, codec, names};
use zenoh::Wait;

#[test]
fn sets_zenoh_never_delivered_are_counted_from_the_sequence_gaps() {
    let namespace = format!("remote-loss-{}", std::process::id());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let endpoint = format!("tcp/127.0.0.1:{port}");
    let server = ZenohEndpoints::listen_on(&endpoint).open().unwrap();
    let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(&endpoint)).unwrap();
    let key = names::predictions_service(&namespace);
    let put = |stream: u32, sequence: u64| {
        let mut set = PredictionSet::default();
        (set.header.stream_id, set.header.sequence) = (stream, sequence);
        server.put(&key, codec::encode_prediction_set(set.view())).wait().unwrap();
    };
    // Until the subscription has reached the stand-in, sets are sent to nobody.
    let mut probe = 0;
    while remote.recv_timeout(Duration::from_millis(50)).unwrap().is_none() {
        put(9, probe);
        probe += 1;
        assert!(probe < 200, "the subscriber never received");
    }
    while remote.recv_timeout(Duration::from_millis(200)).unwrap().is_some() {}
    let before = remote.sets_missed();
    // Stream 0: 0, 1, then 5 (3 missed); stream 1: 7, then 8; stream 0 restarts at 0: no loss.
    for (stream, sequence) in [(0, 0), (0, 1), (0, 5), (1, 7), (1, 8), (0, 0)] {
        put(stream, sequence);
    }
    let mut received = 0;
    while remote.recv_timeout(Duration::from_secs(2)).unwrap().is_some() {
        received += 1;
        if received == 6 {
            break;
        }
    }
    assert_eq!(received, 6);
    assert_eq!(remote.sets_missed() - before, 3);
}
