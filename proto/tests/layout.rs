//! The shared-memory types have the layout their docs promise: other processes (and other
//! languages) map these bytes directly, so a change of size or alignment is a protocol change.

use std::mem::{align_of, size_of};

use cogtraj_proto::{
    AGENT_CAPACITY, AgentFrame, AgentKind, AgentState, GaussianStep, PredictionHeader, TargetPrediction,
};

#[test]
fn agent_state_is_44_bytes_aligned_to_4() {
    assert_eq!(size_of::<AgentState>(), 44);
    assert_eq!(align_of::<AgentState>(), 4);
}

#[test]
fn agent_frame_is_12320_bytes_aligned_to_8() {
    // 32 bytes of header, 256 target ids, 256 agent states.
    assert_eq!(size_of::<AgentFrame>(), 32 + 4 * AGENT_CAPACITY + 44 * AGENT_CAPACITY);
    assert_eq!(size_of::<AgentFrame>(), 12_320);
    assert_eq!(align_of::<AgentFrame>(), 8);
}

#[test]
fn prediction_types_have_the_documented_sizes() {
    assert_eq!(size_of::<GaussianStep>(), 20);
    assert_eq!(size_of::<TargetPrediction>(), 4_572);
    assert_eq!(align_of::<TargetPrediction>(), 4);
    assert_eq!(size_of::<PredictionHeader>(), 88);
    assert_eq!(align_of::<PredictionHeader>(), 8);
}

#[test]
fn pushing_past_capacity_is_refused_and_keeps_the_frame() {
    let mut frame = AgentFrame::default();
    for id in 0..AGENT_CAPACITY as u32 {
        frame.push(AgentState::new(id, AgentKind::Human)).expect("within capacity");
    }
    assert!(frame.push(AgentState::new(999, AgentKind::Human)).is_err());
    assert_eq!(frame.agents().map(<[_]>::len), Some(AGENT_CAPACITY));
}

#[test]
fn a_count_over_capacity_gives_no_agent_view() {
    let mut frame = AgentFrame { agent_count: AGENT_CAPACITY as u32 + 1, ..AgentFrame::default() };
    assert!(frame.agents().is_none());
    frame.target_mode = AgentFrame::TARGETS_LISTED;
    frame.target_count = u32::MAX;
    assert!(frame.targets().is_none());
    frame.target_mode = 7;
    frame.target_count = 0;
    assert!(frame.targets().is_none());
}

#[test]
fn non_finite_fields_are_named() {
    let good = AgentState::new(1, AgentKind::Automated).with_velocity(30.0, 0.1);
    assert_eq!(good.first_non_finite(), None);
    assert_eq!(good.with_velocity(f32::NAN, 0.0).first_non_finite(), Some("v_s"));
    assert_eq!(good.with_acceleration(0.0, f32::INFINITY).first_non_finite(), Some("a_d"));
}

#[test]
fn unknown_kind_bytes_are_refused() {
    let mut agent = AgentState::new(1, AgentKind::Human);
    assert_eq!(agent.agent_kind(), Ok(AgentKind::Human));
    agent.kind = 9;
    assert!(agent.agent_kind().is_err());
}
