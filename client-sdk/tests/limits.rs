//! A namespace's shared-memory limits are reached with an error that names the config key that
//! sets them: with the services a client creates (the default limits), eight perception
//! publishers work and a ninth is refused, likewise subscribers.

use cogtraj_client::services::{self, Opening, ServiceLimits};
use cogtraj_client::{ClientError, PerceptionPublisher, PlannerSubscriber};

fn namespace(label: &str) -> String {
    format!("limits-{label}-{}", std::process::id())
}

#[test]
fn the_publisher_after_the_last_allowed_one_is_refused_naming_the_key() {
    let ns = namespace("publishers");
    let limit = ServiceLimits::default().perception_publishers;
    let publishers: Vec<PerceptionPublisher> =
        (0..limit as u32).map(|stream| PerceptionPublisher::new(&ns, stream).unwrap()).collect();
    assert_eq!(publishers.len(), 8);
    let err = PerceptionPublisher::new(&ns, 99).err().expect("one publisher too many");
    assert!(matches!(err, ClientError::Limit { limit: 8, .. }), "{err}");
    let text = err.to_string();
    assert!(
        text.contains("at most 8 perception publishers") && text.contains("limits.perception_publishers"),
        "{text}"
    );
}

#[test]
fn the_subscriber_after_the_last_allowed_one_is_refused_naming_the_key() {
    let ns = namespace("subscribers");
    let limit = ServiceLimits::default().subscribers;
    let planners: Vec<PlannerSubscriber> = (0..limit).map(|_| PlannerSubscriber::new(&ns).unwrap()).collect();
    assert_eq!(planners.len(), limit);
    let err = PlannerSubscriber::new(&ns).err().expect("one subscriber too many");
    assert!(err.to_string().contains("limits.subscribers"), "{err}");
}

/// A participant that requires more than the existing service offers is told which key.
#[test]
fn requiring_more_than_an_existing_service_offers_names_the_key() {
    let ns = namespace("require");
    let node = services::node("limits-test").unwrap();
    let _joined = services::agents(&node, &ns, Opening::Join).unwrap();
    let more = ServiceLimits { perception_publishers: 12, ..ServiceLimits::default() };
    let err = services::agents(&node, &ns, Opening::Require(&more)).expect_err("12 > 8 publishers");
    assert!(
        matches!(err, ClientError::Settings { setting: "limits.perception_publishers", existing: 8, required: 12, .. }),
        "{err}"
    );
    // Requiring no more than it offers opens it.
    services::agents(&node, &ns, Opening::Require(&ServiceLimits::default())).unwrap();
    // A client joins a service created with other limits as it is.
    let fewer = ServiceLimits { planner_buffer: 2, subscribers: 3, ..ServiceLimits::default() };
    let created = services::predictions(&node, &ns, Opening::Require(&fewer)).unwrap();
    let joined = services::predictions(&node, &ns, Opening::Join).unwrap();
    use iceoryx2::prelude::PortFactory;
    assert_eq!(joined.static_config().max_subscribers(), 3);
    assert_eq!(created.static_config().subscriber_max_buffer_size(), 2);
}
