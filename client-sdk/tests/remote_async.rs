//! The remote subscriber's async receive, on a loopback-only session: a set put on the
//! predictions key arrives decoded, and a foreign payload comes back as a decode error without
//! ending the subscription.

use cogtraj_client::{ClientError, RemoteSubscriber, ZenohEndpoints};
use cogtraj_proto::{ModelId, PredictionHeader, PredictionSet, codec, names};
use zenoh::Wait;

#[tokio::test(flavor = "multi_thread", worker_threads = 1)]
async fn recv_async_decodes_sets_and_survives_foreign_payloads() {
    let namespace = format!("async-{}", std::process::id());
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let remote =
        RemoteSubscriber::new(&namespace, &ZenohEndpoints::listen_on(format!("tcp/127.0.0.1:{port}"))).unwrap();
    let key = names::predictions_service(&namespace);
    let set = PredictionSet {
        header: PredictionHeader { sequence: 9, model: ModelId::new("test"), ..PredictionHeader::default() },
        targets: vec![],
    };
    remote.session().put(&key, b"foreign".to_vec()).wait().unwrap();
    remote.session().put(&key, codec::encode_prediction_set(set.view())).wait().unwrap();
    let first = remote.recv_async().await;
    assert!(matches!(first, Err(ClientError::Decode { .. })), "{first:?}");
    let second = remote.recv_async().await.unwrap();
    assert_eq!(second, set);
}
