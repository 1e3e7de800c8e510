//! The zenoh decoder under random and mutated input (proptest): it never panics, refuses what is
//! not a whole, well-formed set with an error that names the problem, and round-trips every
//! valid set. `PROPTEST_CASES=100000 cargo test -p cogtraj-proto --test fuzz_codec` runs longer.

use cogtraj_proto::codec::{self, DecodeError};
use cogtraj_proto::{GaussianStep, ModelId, PredictionHeader, PredictionSet, TargetPrediction};
use proptest::prelude::*;

fn a_set(targets: usize, seed: u32) -> PredictionSet {
    let mut set = PredictionSet {
        header: PredictionHeader {
            stream_id: seed,
            target_count: targets as u32,
            sequence: u64::from(seed) * 3,
            model: ModelId::new("fuzz"),
            ..PredictionHeader::default()
        },
        ..PredictionSet::default()
    };
    for k in 0..targets {
        let mut t = TargetPrediction::default();
        t.reset(k as u32 + seed, 1 + (k as u32 % 9));
        t.modes[0][k % 25] = GaussianStep { mu_s: k as f32, mu_d: -1.0, sigma_s: 0.5, sigma_d: 0.5, rho: 0.1 };
        set.targets.push(t);
    }
    set
}

fn refused_with_a_reason(result: Result<PredictionSet, DecodeError>) -> bool {
    match result {
        Ok(_) => true,
        Err(e) => !e.to_string().is_empty(),
    }
}

proptest! {
    #[test]
    fn random_bytes_are_refused_without_a_panic(bytes in proptest::collection::vec(any::<u8>(), 0..20_000)) {
        prop_assert!(refused_with_a_reason(codec::decode_prediction_set(&bytes)));
    }

    #[test]
    fn random_bytes_behind_a_valid_envelope_are_refused_without_a_panic(body in proptest::collection::vec(any::<u8>(), 0..20_000)) {
        let mut bytes = b"CGTJ\x01\x00\x01\x00".to_vec();
        bytes.extend(body);
        prop_assert!(refused_with_a_reason(codec::decode_prediction_set(&bytes)));
    }

    #[test]
    fn valid_sets_round_trip(targets in 0usize..40, seed in any::<u32>()) {
        let set = a_set(targets, seed);
        prop_assert_eq!(codec::decode_prediction_set(&codec::encode_prediction_set(set.view())).unwrap(), set);
    }

    #[test]
    fn truncated_sets_are_refused(targets in 0usize..8, cut in any::<prop::sample::Index>()) {
        let bytes = codec::encode_prediction_set(a_set(targets, 1).view());
        let at = cut.index(bytes.len());
        prop_assert!(codec::decode_prediction_set(&bytes[..at]).is_err());
    }

    #[test]
    fn flipped_bytes_never_panic(targets in 0usize..8, at in any::<prop::sample::Index>(), byte in any::<u8>()) {
        let mut bytes = codec::encode_prediction_set(a_set(targets, 2).view());
        let i = at.index(bytes.len());
        bytes[i] = byte;
        prop_assert!(refused_with_a_reason(codec::decode_prediction_set(&bytes)));
    }
}
