//! A process that speaks another payload type cannot open a cogtraj service: iceoryx2 checks the
//! type name and layout, so foreign bytes never reach the server.

use cogtraj_client::services;
mod support;

use iceoryx2::prelude::*;
use support::unique_namespace;

#[test]
fn a_foreign_payload_type_cannot_open_the_agents_service() {
    let namespace = unique_namespace("foreign");
    let node = services::node("foreign-test").expect("node");
    let _agents = services::agents(&node, &namespace, services::Opening::Join).expect("the cogtraj service");
    let name = ServiceName::new(&cogtraj_proto::names::agents_service(&namespace)).expect("name");
    let foreign = node.service_builder(&name).publish_subscribe::<[u8; 64]>().open();
    assert!(foreign.is_err(), "a [u8; 64] payload opened the AgentFrame service");
}
