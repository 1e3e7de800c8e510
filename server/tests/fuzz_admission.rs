//! Frame admission under random frames (proptest): whatever the counts, modes, timestamps, ids
//! and float bits, it never panics; a frame it accepts yields only finite agents with distinct
//! ids and targets among them; a frame it refuses gets a reason. `PROPTEST_CASES=...` for more.

use cogtraj_proto::{AGENT_CAPACITY, AgentFrame, AgentState, now_ns};
use cogtraj_server::admission::Admission;
use proptest::prelude::*;

fn float() -> impl Strategy<Value = f32> {
    prop_oneof![
        8 => -500.0f32..500.0,
        1 => Just(f32::NAN),
        1 => Just(f32::INFINITY),
        1 => any::<u32>().prop_map(f32::from_bits),
    ]
}

fn agent() -> impl Strategy<Value = AgentState> {
    (0u32..40, float(), float(), float(), any::<u8>()).prop_map(|(id, s, d, v, kind)| AgentState {
        id,
        s,
        d,
        v_s: v,
        kind: kind % 4,
        ..AgentState::default()
    })
}

fn frame() -> impl Strategy<Value = AgentFrame> {
    (
        proptest::collection::vec(agent(), 0..60),
        prop_oneof![4 => 0u32..60, 1 => any::<u32>()],
        prop_oneof![4 => 0u32..2, 1 => any::<u32>()],
        prop_oneof![4 => 0u32..20, 1 => any::<u32>()],
        proptest::collection::vec(0u32..45, 0..20),
        prop_oneof![3 => Just(0i64), 1 => -10_000_000_000i64..10_000_000_000],
    )
        .prop_map(|(agents, count, mode, target_count, targets, skew)| {
            let mut f = AgentFrame::default();
            for (k, a) in agents.iter().enumerate() {
                f.agents[k] = *a;
            }
            for (k, t) in targets.iter().enumerate() {
                f.targets[k] = *t;
            }
            f.agent_count = count;
            f.target_mode = mode;
            f.target_count = target_count;
            f.timestamp_ns = (now_ns() as i64 + skew).max(0) as u64;
            f
        })
}

proptest! {
    #[test]
    fn random_frames_are_admitted_or_refused_without_a_panic(f in frame(), previous in proptest::option::of(any::<u64>())) {
        let mut admission = Admission::new();
        match admission.check(&f, previous) {
            Ok(_) => {
                let agents = admission.agents();
                prop_assert!(agents.len() <= AGENT_CAPACITY);
                prop_assert!(agents.iter().all(|a| a.first_non_finite().is_none()));
                let mut ids: Vec<u32> = agents.iter().map(|a| a.id).collect();
                ids.sort_unstable();
                let before = ids.len();
                ids.dedup();
                prop_assert_eq!(before, ids.len(), "duplicate ids admitted");
                prop_assert!(admission.targets().iter().all(|t| ids.binary_search(t).is_ok()));
            }
            Err(reason) => prop_assert!(!reason.to_string().is_empty()),
        }
    }
}
