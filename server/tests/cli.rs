//! The `cogtraj-server` command line: help, the documented defaults, and clear errors for missing
//! or malformed configuration files.

use std::process::Command;

fn server(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_cogtraj-server")).args(args).output().expect("the binary runs")
}

#[test]
fn help_lists_the_subcommands() {
    let out = server(&["--help"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    for word in ["serve", "demo", "config"] {
        assert!(text.contains(word), "{text}");
    }
}

#[test]
fn config_prints_the_documented_defaults() {
    let out = server(&["config"]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    let parsed: cogtraj_server::config::RawConfig = toml::from_str(&text).expect("valid TOML");
    assert_eq!(parsed, cogtraj_server::config::RawConfig::defaults());
}

#[test]
fn a_missing_config_file_is_a_clear_error() {
    let out = server(&["serve", "--config", "/nonexistent/cogtraj.toml", "--no-zenoh"]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("cannot read config file /nonexistent/cogtraj.toml"), "{err}");
}

#[test]
fn a_malformed_config_file_names_file_and_line() {
    let path = std::env::temp_dir().join(format!("cogtraj-cli-bad-{}.toml", std::process::id()));
    std::fs::write(&path, "namespace = \"ok\"\nwait = \"sometimes\"\n").unwrap();
    let out = server(&["serve", "--config", path.to_str().unwrap(), "--no-zenoh"]);
    std::fs::remove_file(&path).unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("is invalid") && err.contains("line 2"), "{err}");
}

#[test]
fn an_invalid_namespace_flag_is_refused_before_anything_starts() {
    let out = server(&["serve", "--namespace", "a/b", "--no-zenoh"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("namespace"));
}

/// The cognitive model is the default: weights that are missing, or a tensor file cut short,
/// stop the server at start with the file named (and before any service exists).
#[test]
fn bad_weights_stop_the_server_naming_the_file() {
    let namespace = format!("cli-weights-{}", std::process::id());
    let out = server(&["serve", "--weights", "/nonexistent/weights", "--no-zenoh", "--namespace", &namespace]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("/nonexistent/weights/model.json"), "{err}");

    let dir = std::env::temp_dir().join(format!("cogtraj-cli-weights-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shipped = std::path::Path::new(cogtraj_server::config::SHIPPED_WEIGHTS);
    std::fs::copy(shipped.join("model.json"), dir.join("model.json")).unwrap();
    let bytes = std::fs::read(shipped.join("model.safetensors")).unwrap();
    std::fs::write(dir.join("model.safetensors"), &bytes[..1000]).unwrap();
    let out = server(&["serve", "--weights", dir.to_str().unwrap(), "--no-zenoh", "--namespace", &namespace]);
    std::fs::remove_dir_all(&dir).unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("model.safetensors") && err.contains("does not match the model card"), "{err}");
}
