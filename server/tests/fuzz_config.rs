//! The configuration reader under random TOML (proptest): keys of the real schema with values of
//! every type, and arbitrary text. It never panics; what it refuses names the file or the key.

use cogtraj_server::config::RawConfig;
use proptest::prelude::*;

const KEYS: [&str; 14] = [
    "namespace",
    "wait",
    "model",
    "weights",
    "backend",
    "precision",
    "engine_threads",
    "features",
    "frame_period_ms",
    "history_frames",
    "evict_after_ms",
    "max_streams",
    "frame_buffer",
    "log_interval_s",
];

fn value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        any::<bool>().prop_map(|v| v.to_string()),
        "[a-z0-9_/-]{0,12}".prop_map(|s| format!("\"{s}\"")),
        Just("[\"tcp/127.0.0.1:1\"]".to_string()),
        Just("{}".to_string()),
    ]
}

fn document() -> impl Strategy<Value = String> {
    let line = (proptest::sample::select(KEYS.to_vec()), value()).prop_map(|(k, v)| format!("{k} = {v}"));
    (proptest::collection::vec(line, 0..8), proptest::option::of(proptest::collection::vec(value(), 0..3))).prop_map(
        |(lines, zenoh)| {
            let mut text = lines.join("\n");
            if let Some(values) = zenoh {
                text.push_str("\n[zenoh]\n");
                for (k, v) in ["listen", "connect", "enabled"].iter().zip(values) {
                    text.push_str(&format!("{k} = {v}\n"));
                }
            }
            text
        },
    )
}

fn check(text: &str) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fuzz.toml");
    std::fs::write(&path, text).unwrap();
    match RawConfig::from_file(&path) {
        Ok(raw) => {
            if let Err(e) = RawConfig::defaults().overridden_by(raw).validate() {
                prop_assert!(!e.to_string().is_empty());
            }
        }
        Err(e) => prop_assert!(e.to_string().contains("fuzz.toml"), "{e}"),
    }
    Ok(())
}

proptest! {
    #[test]
    fn random_configs_are_read_or_refused_with_a_reason(text in document()) {
        check(&text)?;
    }

    #[test]
    fn arbitrary_text_is_refused_without_a_panic(text in "\\PC{0,300}") {
        check(&text)?;
    }
}
