//! The configuration reader under random TOML (proptest): keys of the real schema with values of
//! every type, and arbitrary text. It never panics; what it refuses names the file or the key.
//!
//! The committed corpus (`tests/corpus/config/`) holds seed files: `valid-*` must be read and
//! validated, `bad-*` refused; every run replays them and mutates them. A file a longer run finds
//! goes into the corpus as `bad-<what>.toml`.

use cogtraj_server::config::RawConfig;
use proptest::prelude::*;

const KEYS: [&str; 15] = [
    "namespace",
    "wait",
    "model",
    "weights",
    "backend",
    "precision",
    "engine_threads",
    "cpus",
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

fn corpus() -> Vec<(String, String)> {
    let dir = cogtraj_proto::package_dir!().join("tests/corpus/config");
    let mut files: Vec<(String, String)> = std::fs::read_dir(dir)
        .expect("the committed corpus")
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), std::fs::read_to_string(&p).unwrap()))
        .collect();
    files.sort();
    files
}

#[test]
fn the_corpus_replays_as_labelled() {
    let files = corpus();
    assert!(files.len() >= 10, "the corpus is committed");
    let dir = tempfile::tempdir().unwrap();
    for (name, text) in files {
        let path = dir.path().join(&name);
        std::fs::write(&path, &text).unwrap();
        let outcome = RawConfig::from_file(&path)
            .map_err(|e| e.to_string())
            .and_then(|raw| RawConfig::defaults().overridden_by(raw).validate().map_err(|e| e.to_string()));
        match outcome {
            Ok(_) => assert!(name.starts_with("valid-"), "{name} was accepted"),
            Err(e) => assert!(name.starts_with("bad-") && !e.is_empty(), "{name}: {e}"),
        }
    }
}

proptest! {
    #[test]
    fn mutated_corpus_files_are_read_or_refused_with_a_reason(
        entry in any::<prop::sample::Index>(),
        at in any::<prop::sample::Index>(),
        insert in "\\PC{0,8}",
        cut in any::<prop::sample::Index>(),
    ) {
        let files = corpus();
        let text = &files[entry.index(files.len())].1;
        let chars: Vec<char> = text.chars().collect();
        let i = at.index(chars.len() + 1);
        let mut mutated: String = chars[..i].iter().collect();
        mutated.push_str(&insert);
        let rest: String = chars[i..].iter().collect();
        mutated.push_str(&rest[..rest.char_indices().nth(cut.index(rest.chars().count() + 1)).map_or(rest.len(), |(b, _)| b)]);
        check(&mutated)?;
    }


    #[test]
    fn random_configs_are_read_or_refused_with_a_reason(text in document()) {
        check(&text)?;
    }

    #[test]
    fn arbitrary_text_is_refused_without_a_panic(text in "\\PC{0,300}") {
        check(&text)?;
    }
}
