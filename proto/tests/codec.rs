//! The remote codec round-trips prediction sets and refuses everything else with a clear error.

use cogtraj_proto::codec::{self, DecodeError, ENVELOPE_BYTES, MAX_MESSAGE_BYTES};
use cogtraj_proto::{GaussianStep, ModelId, PredictionHeader, PredictionSet, TargetPrediction};

fn sample_set(targets: usize) -> PredictionSet {
    let targets: Vec<TargetPrediction> = (0..targets)
        .map(|i| {
            let mut t = TargetPrediction { agent_id: i as u32 + 10, mode_count: 1, ..Default::default() };
            t.probabilities[0] = 1.0;
            for (k, step) in t.modes[0].iter_mut().enumerate() {
                *step = GaussianStep { mu_s: k as f32, mu_d: -1.5, sigma_s: 0.5, sigma_d: 0.2, rho: 0.1 };
            }
            t
        })
        .collect();
    PredictionSet {
        header: PredictionHeader {
            stream_id: 3,
            target_count: targets.len() as u32,
            sequence: 42,
            frame_timestamp_ns: 1_700_000_000_000_000_000,
            published_at_ns: 1_700_000_000_000_500_000,
            model: ModelId::new("constant-velocity"),
            ..Default::default()
        },
        targets,
    }
}

#[test]
fn a_prediction_set_round_trips() {
    let set = sample_set(5);
    let bytes = codec::encode_prediction_set(set.view());
    let back = codec::decode_prediction_set(&bytes).expect("decodes");
    assert_eq!(back, set);
    assert_eq!(back.header.model.as_str(), "constant-velocity");
}

#[test]
fn encoding_into_a_reused_buffer_gives_the_same_bytes() {
    let set = sample_set(3);
    let mut buffer = vec![0xAA; 17];
    codec::encode_prediction_set_into(set.view(), &mut buffer);
    assert_eq!(buffer, codec::encode_prediction_set(set.view()));
}

#[test]
fn every_truncation_is_refused_without_panicking() {
    let bytes = codec::encode_prediction_set(sample_set(2).view());
    for len in 0..bytes.len() {
        let result = codec::decode_prediction_set(&bytes[..len]);
        match result {
            Err(DecodeError::Truncated { .. }) => assert!(len < ENVELOPE_BYTES),
            Err(DecodeError::Malformed(_)) => assert!(len >= ENVELOPE_BYTES),
            other => panic!("truncated to {len} bytes gave {other:?}"),
        }
    }
}

#[test]
fn foreign_payloads_are_refused() {
    let err = codec::decode_prediction_set(b"{\"hello\": \"zenoh\"}").unwrap_err();
    assert!(matches!(err, DecodeError::Foreign { .. }), "{err}");
}

#[test]
fn another_schema_version_is_refused() {
    let mut bytes = codec::encode_prediction_set(sample_set(1).view());
    bytes[4] = bytes[4].wrapping_add(1);
    let err = codec::decode_prediction_set(&bytes).unwrap_err();
    assert!(matches!(err, DecodeError::UnsupportedVersion { .. }), "{err}");
}

#[test]
fn another_message_kind_is_refused() {
    let mut bytes = codec::encode_prediction_set(sample_set(1).view());
    bytes[6] = 200;
    let err = codec::decode_prediction_set(&bytes).unwrap_err();
    assert!(matches!(err, DecodeError::WrongKind { found: 200, .. }), "{err}");
}

#[test]
fn oversized_payloads_are_refused_before_decoding() {
    let mut bytes = codec::encode_prediction_set(sample_set(1).view());
    bytes.resize(MAX_MESSAGE_BYTES + 1, 0);
    let err = codec::decode_prediction_set(&bytes).unwrap_err();
    assert!(matches!(err, DecodeError::Oversized { .. }), "{err}");
}

#[test]
fn trailing_bytes_are_refused() {
    let mut bytes = codec::encode_prediction_set(sample_set(1).view());
    bytes.extend_from_slice(&[1, 2, 3]);
    let err = codec::decode_prediction_set(&bytes).unwrap_err();
    assert!(matches!(err, DecodeError::TrailingBytes { extra: 3 }), "{err}");
}

#[test]
fn a_header_that_miscounts_its_targets_is_refused() {
    let mut set = sample_set(2);
    set.header.target_count = 7;
    let bytes = codec::encode_prediction_set(set.view());
    let err = codec::decode_prediction_set(&bytes).unwrap_err();
    assert!(matches!(err, DecodeError::Inconsistent(_)), "{err}");
}

#[test]
fn a_huge_declared_length_is_refused_not_allocated() {
    // Envelope, a valid header, then a target count claiming u64::MAX elements.
    let set = sample_set(0);
    let mut bytes = codec::encode_prediction_set(set.view());
    let len_at = bytes.len() - 8;
    bytes[len_at..].copy_from_slice(&u64::MAX.to_le_bytes());
    let err = codec::decode_prediction_set(&bytes).unwrap_err();
    assert!(matches!(err, DecodeError::Inconsistent(_) | DecodeError::Malformed(_)), "{err}");
}

/// The field-by-field target encoding is byte for byte what bincode writes through serde, with
/// every field holding a distinct value.
#[test]
fn the_body_is_exactly_bincode() {
    let mut set = sample_set(3);
    for (i, t) in set.targets.iter_mut().enumerate() {
        t.mode_count = 9;
        for (m, mode) in t.modes.iter_mut().enumerate() {
            t.probabilities[m] = 0.1 * m as f32 + i as f32;
            for (k, step) in mode.iter_mut().enumerate() {
                let x = (i * 10_000 + m * 100 + k) as f32;
                *step = GaussianStep { mu_s: x, mu_d: -x, sigma_s: x + 0.25, sigma_d: x + 0.5, rho: 1.0 / (x + 1.0) };
            }
        }
        t.safety = cogtraj_proto::SafetyScores { inverse_ttc: 0.5, tet_s: 1.2, tit_s2: 0.7, rti: 0.3 };
        t.behaviour = cogtraj_proto::BehaviourScores { bmi: 2.0, bti: 3.0, bci: 4.0 };
    }
    let ours = codec::encode_prediction_set(set.view());
    let config = bincode::config::standard().with_little_endian().with_fixed_int_encoding();
    let theirs = bincode::serde::encode_to_vec(set.view(), config).unwrap();
    assert_eq!(&ours[ENVELOPE_BYTES..], &theirs[..]);
    assert_eq!(codec::decode_prediction_set(&ours).unwrap(), set);
}
