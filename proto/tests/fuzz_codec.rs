//! The zenoh decoder under random and mutated input (proptest): it never panics, refuses what is
//! not a whole, well-formed set with an error that names the problem, and round-trips every
//! valid set. `PROPTEST_CASES=100000 cargo test -p cogtraj-proto --test fuzz_codec` runs longer.
//!
//! The committed corpus (`tests/corpus/codec/`) holds seed payloads: `valid-*` must decode and
//! re-encode to the same bytes, `bad-*` must be refused; every run replays them and mutates them.
//! An input a longer run finds goes into the corpus as `bad-<what>.bin`.
//! `cargo test -p cogtraj-proto --test fuzz_codec -- --ignored write_the_seed_corpus` rewrites the
//! generated seeds.

use std::path::PathBuf;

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

fn corpus_dir() -> PathBuf {
    cogtraj_proto::package_dir!().join("tests/corpus/codec")
}

/// Every corpus file, by name, sorted.
fn corpus() -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(corpus_dir())
        .expect("the committed corpus")
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read(&p).unwrap()))
        .collect();
    files.sort();
    files
}

#[test]
#[ignore = "rewrites the committed seed corpus"]
fn write_the_seed_corpus() {
    let dir = corpus_dir();
    std::fs::create_dir_all(&dir).unwrap();
    let write = |name: &str, bytes: &[u8]| std::fs::write(dir.join(name), bytes).unwrap();
    let three = codec::encode_prediction_set(a_set(3, 7).view());
    write("valid-empty.bin", &codec::encode_prediction_set(a_set(0, 1).view()));
    write("valid-3-targets.bin", &three);
    write("valid-12-targets.bin", &codec::encode_prediction_set(a_set(12, 9).view()));
    write("bad-envelope-only.bin", &three[..8]);
    write("bad-truncated.bin", &three[..three.len() - 1]);
    let mut other = three.clone();
    other[4] = 99;
    write("bad-version.bin", &other);
    let mut other = three.clone();
    other[6] = 77;
    write("bad-kind.bin", &other);
    let mut other = three.clone();
    other[..4].copy_from_slice(b"XXXX");
    write("bad-magic.bin", &other);
    let mut other = three;
    other.extend_from_slice(&[0; 5]);
    write("bad-trailing-bytes.bin", &other);
    write("bad-text.bin", b"not a cogtraj message");
}

#[test]
fn the_corpus_replays_as_labelled() {
    let files = corpus();
    assert!(files.len() >= 10, "the corpus is committed");
    for (name, bytes) in files {
        let decoded = codec::decode_prediction_set(&bytes);
        if name.starts_with("valid-") {
            let set = decoded.unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(codec::encode_prediction_set(set.view()), bytes, "{name} re-encodes to its bytes");
        } else {
            let error = decoded.err().unwrap_or_else(|| panic!("{name} was accepted"));
            assert!(!error.to_string().is_empty(), "{name}");
        }
    }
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
    fn mutated_corpus_entries_never_panic(
        entry in any::<prop::sample::Index>(),
        at in any::<prop::sample::Index>(),
        byte in any::<u8>(),
        cut in any::<prop::sample::Index>(),
    ) {
        let files = corpus();
        let mut bytes = files[entry.index(files.len())].1.clone();
        if !bytes.is_empty() {
            let i = at.index(bytes.len());
            bytes[i] = byte;
            bytes.truncate(cut.index(bytes.len() + 1));
        }
        prop_assert!(refused_with_a_reason(codec::decode_prediction_set(&bytes)));
    }

    #[test]
    fn flipped_bytes_never_panic(targets in 0usize..8, at in any::<prop::sample::Index>(), byte in any::<u8>()) {
        let mut bytes = codec::encode_prediction_set(a_set(targets, 2).view());
        let i = at.index(bytes.len());
        bytes[i] = byte;
        prop_assert!(refused_with_a_reason(codec::decode_prediction_set(&bytes)));
    }
}
