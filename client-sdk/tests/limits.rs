//! A namespace's shared-memory limits are reached with an error that names the limit: eight
//! perception publishers work and a ninth is refused, likewise planners.

use cogtraj_client::{ClientError, PerceptionPublisher, PlannerSubscriber, services};

fn namespace(label: &str) -> String {
    format!("limits-{label}-{}", std::process::id())
}

#[test]
fn the_publisher_after_the_last_allowed_one_is_refused_naming_the_limit() {
    let ns = namespace("publishers");
    let publishers: Vec<PerceptionPublisher> =
        (0..services::MAX_PUBLISHERS as u32).map(|stream| PerceptionPublisher::new(&ns, stream).unwrap()).collect();
    assert_eq!(publishers.len(), 8);
    let err = PerceptionPublisher::new(&ns, 99).err().expect("one publisher too many");
    assert!(matches!(err, ClientError::Limit { limit: 8, .. }), "{err}");
    let text = err.to_string();
    assert!(text.contains("at most 8 perception publishers") && text.contains("MAX_PUBLISHERS"), "{text}");
}

#[test]
fn the_subscriber_after_the_last_allowed_one_is_refused_naming_the_limit() {
    let ns = namespace("subscribers");
    let planners: Vec<PlannerSubscriber> =
        (0..services::MAX_SUBSCRIBERS).map(|_| PlannerSubscriber::new(&ns).unwrap()).collect();
    assert_eq!(planners.len(), services::MAX_SUBSCRIBERS);
    let err = PlannerSubscriber::new(&ns).err().expect("one subscriber too many");
    assert!(err.to_string().contains("MAX_SUBSCRIBERS"), "{err}");
}
