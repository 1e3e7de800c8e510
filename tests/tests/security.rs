//! Strangers on the zenoh endpoint: with a users file and access control, a client without
//! credentials cannot connect, an authenticated user who is not a reader neither receives nor
//! injects (a spoofed set, a metrics queryable of its own), and a reader gets the server's sets
//! and metrics. The same deployment without them delivers the spoof: what the security stops.
//!
//! Mutual TLS does the same with certificates: no certificate, or one from another authority, no
//! connection; a certificate whose common name is not a reader, nothing received.
//!
//! The server runs as a zenoh router (the deployment where it forwards between the sessions that
//! connect to it, and so where injection can reach another subscriber); every other session is a
//! client of it, in this test process.

mod support;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use std::path::{Path, PathBuf};
use std::process::Command;

use cogtraj_client::{PerceptionPublisher, RemoteSubscriber, TlsFiles, ZenohEndpoints, ZenohMode};
use cogtraj_proto::{AgentKind, AgentState, PredictionSet, codec, names};
use zenoh::Wait;

const SPOOFED_SEQUENCE: u64 = 900_000;

/// Sends a 10-agent frame every 20 ms on `namespace` until dropped.
struct Perception(Arc<AtomicBool>, Option<std::thread::JoinHandle<()>>);

impl Perception {
    fn start(namespace: &str) -> Self {
        let stop = Arc::new(AtomicBool::new(false));
        let (flag, namespace) = (Arc::clone(&stop), namespace.to_owned());
        let thread = std::thread::spawn(move || {
            let mut perception = PerceptionPublisher::new(&namespace, 0).unwrap();
            while !flag.load(Ordering::Relaxed) {
                let mut frame = perception.loan().unwrap();
                for id in 0..10 {
                    frame.push(AgentState::new(id, AgentKind::Human).with_velocity(20.0, 0.0)).unwrap();
                }
                frame.send().unwrap();
                std::thread::sleep(Duration::from_millis(20));
            }
        });
        Self(stop, Some(thread))
    }
}

impl Drop for Perception {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Relaxed);
        if let Some(thread) = self.1.take() {
            let _ = thread.join();
        }
    }
}

/// What a stranger tries: a spoofed set on the predictions key, and a metrics queryable of its
/// own that answers "spoof". Returns the queryable, which must stay declared.
fn spoof(session: &zenoh::Session, namespace: &str) -> zenoh::query::Queryable<()> {
    let queryable = session
        .declare_queryable(names::metrics_key(namespace))
        .callback(|query| {
            let _ = query.reply(query.key_expr().clone(), "spoof").wait();
        })
        .wait()
        .unwrap();
    let mut set = PredictionSet::default();
    set.header.sequence = SPOOFED_SEQUENCE;
    let bytes = codec::encode_prediction_set(set.view());
    for _ in 0..20 {
        session.put(names::predictions_service(namespace), bytes.clone()).wait().unwrap();
        std::thread::sleep(Duration::from_millis(10));
    }
    queryable
}

/// The sequences `reader` receives in `window`, and the payloads every metrics reply carried.
fn observe(reader: &RemoteSubscriber, namespace: &str, window: Duration) -> (Vec<u64>, Vec<String>) {
    let mut sequences = Vec::new();
    let end = Instant::now() + window;
    while Instant::now() < end {
        if let Ok(Some(set)) = reader.recv_timeout(Duration::from_millis(50)) {
            sequences.push(set.header.sequence);
        }
    }
    let replies = reader.session().get(names::metrics_key(namespace)).timeout(Duration::from_secs(2)).wait().unwrap();
    let mut answers = Vec::new();
    while let Ok(reply) = replies.recv() {
        if let Ok(sample) = reply.result() {
            answers.push(String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned());
        }
    }
    (sequences, answers)
}

fn client(endpoint: &str) -> ZenohEndpoints {
    ZenohEndpoints::connect_to(endpoint).in_mode(ZenohMode::Client)
}

#[test]
fn without_credentials_nobody_connects_and_without_a_grant_nobody_reads_or_injects() {
    let namespace = support::unique_namespace("secure");
    let endpoint = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let dir = tempfile::tempdir().unwrap();
    let users = dir.path().join("users");
    std::fs::write(&users, "planner:planner-secret\nrogue:rogue-secret\n").unwrap();
    let config = dir.path().join("server.toml");
    let toml = format!("[zenoh]\nusers_file = {:?}\nreaders = [\"planner\"]\n", users.display().to_string());
    std::fs::write(&config, toml).unwrap();
    let _server = support::start_server(
        &namespace,
        &endpoint,
        &["--model", "constant-velocity", "--zenoh-mode", "router", "--config", config.to_str().unwrap()],
    )
    .unwrap();
    let _perception = Perception::start(&namespace);

    let planner = RemoteSubscriber::new(&namespace, &client(&endpoint).with_credentials("planner", "planner-secret"))
        .expect("the reader connects");
    let report = planner.wait_for_server(Duration::from_secs(20)).expect("the reader gets the metrics");
    assert_eq!(report.model, "constant-velocity");

    // No credentials, or wrong ones: no session at all.
    assert!(RemoteSubscriber::new(&namespace, &client(&endpoint)).is_err(), "a client without credentials connected");
    let wrong = client(&endpoint).with_credentials("planner", "guess");
    assert!(RemoteSubscriber::new(&namespace, &wrong).is_err(), "a client with a wrong password connected");

    // Authenticated but granted nothing: it receives nothing, and what it sends reaches nobody.
    let rogue = RemoteSubscriber::new(&namespace, &client(&endpoint).with_credentials("rogue", "rogue-secret"))
        .expect("an authenticated user connects");
    let (rogue_seen, rogue_answers) = observe(&rogue, &namespace, Duration::from_millis(500));
    assert!(rogue_seen.is_empty() && rogue_answers.is_empty(), "{rogue_seen:?} {rogue_answers:?}");
    // (zenoh delivers a session's own puts and queries to itself, so the rogue spoofs only after
    // looking.)
    let _queryable = spoof(rogue.session(), &namespace);
    let (seen, answers) = observe(&planner, &namespace, Duration::from_millis(500));
    assert!(!seen.is_empty(), "the reader keeps receiving");
    assert!(!seen.contains(&SPOOFED_SEQUENCE), "the spoofed set reached the reader");
    assert_eq!(answers.len(), 1, "{answers:?}");
    assert!(answers[0].contains("constant-velocity"), "{answers:?}");
}

/// The control: the same deployment with no users file delivers a stranger's spoofed set and
/// metrics answer to the subscriber, so the test above shows what the security changes.
#[test]
fn without_security_a_stranger_injects() {
    let namespace = support::unique_namespace("open");
    let endpoint = format!("tcp/127.0.0.1:{}", support::free_port().unwrap());
    let _server =
        support::start_server(&namespace, &endpoint, &["--model", "constant-velocity", "--zenoh-mode", "router"])
            .unwrap();
    let _perception = Perception::start(&namespace);
    let planner = RemoteSubscriber::new(&namespace, &client(&endpoint)).unwrap();
    planner.wait_for_server(Duration::from_secs(20)).unwrap();
    let stranger = RemoteSubscriber::new(&namespace, &client(&endpoint)).unwrap();
    stranger.wait_for_server(Duration::from_secs(20)).unwrap();
    let _queryable = spoof(stranger.session(), &namespace);
    let (seen, answers) = observe(&planner, &namespace, Duration::from_millis(300));
    assert!(seen.contains(&SPOOFED_SEQUENCE), "{seen:?}");
    assert!(answers.iter().any(|a| a == "spoof"), "{answers:?}");
}

/// Runs `openssl` with `args` in `dir`.
fn openssl(dir: &Path, args: &[&str]) {
    let out =
        Command::new("openssl").args(args).current_dir(dir).output().expect("openssl (scripts/setup installs it)");
    assert!(out.status.success(), "openssl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

/// A certificate authority `<ca>.pem` in `dir`, and for each name a key and a certificate signed
/// by it with that common name (and 127.0.0.1 as address); returns the paths of `name`.
fn certificates(dir: &Path, ca: &str, names: &[&str]) {
    let ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"];
    let ca_key = format!("{ca}.key");
    let ca_pem = format!("{ca}.pem");
    let subject = format!("/CN={ca}");
    openssl(
        dir,
        &[&["req", "-x509"][..], &ec, &["-keyout", &ca_key, "-out", &ca_pem, "-days", "2", "-subj", &subject]].concat(),
    );
    std::fs::write(dir.join("san.ext"), "subjectAltName=IP:127.0.0.1,DNS:localhost\n").unwrap();
    for name in names {
        let (key, csr, pem, subject) =
            (format!("{name}.key"), format!("{name}.csr"), format!("{name}.pem"), format!("/CN={name}"));
        openssl(dir, &[&["req"][..], &ec, &["-keyout", &key, "-out", &csr, "-subj", &subject]].concat());
        openssl(
            dir,
            &[
                "x509",
                "-req",
                "-in",
                &csr,
                "-CA",
                &ca_pem,
                "-CAkey",
                &ca_key,
                "-CAcreateserial",
                "-out",
                &pem,
                "-days",
                "2",
                "-extfile",
                "san.ext",
            ],
        );
    }
}

fn tls_files(dir: &Path, ca: &str, name: &str, mutual: bool) -> TlsFiles {
    TlsFiles {
        ca_certificate: dir.join(format!("{ca}.pem")),
        certificate: dir.join(format!("{name}.pem")),
        private_key: dir.join(format!("{name}.key")),
        mutual,
    }
}

#[test]
fn with_mutual_tls_only_a_readers_certificate_receives() {
    let namespace = support::unique_namespace("mtls");
    let dir = tempfile::tempdir().unwrap();
    certificates(dir.path(), "ca", &["server", "planner", "rogue"]);
    certificates(dir.path(), "other-ca", &["impostor"]);
    let endpoint = format!("tls/127.0.0.1:{}", support::free_port().unwrap());
    let d = dir.path().display();
    let toml = format!(
        "[zenoh]\nreaders = [\"planner\"]\n[zenoh.tls]\nca_certificate = \"{d}/ca.pem\"\ncertificate = \"{d}/server.pem\"\n\
         private_key = \"{d}/server.key\"\nmutual = true\n"
    );
    let config = dir.path().join("server.toml");
    std::fs::write(&config, toml).unwrap();
    let flags = ["--model", "constant-velocity", "--zenoh-mode", "router", "--config", config.to_str().unwrap()];
    let _server = support::start_server(&namespace, &endpoint, &flags).unwrap();
    let _perception = Perception::start(&namespace);

    let as_participant = |ca: &str, name: &str| {
        let mut endpoints = client(&endpoint);
        endpoints.security.tls = Some(tls_files(dir.path(), ca, name, true));
        RemoteSubscriber::new(&namespace, &endpoints)
    };
    let planner = as_participant("ca", "planner").expect("the reader's certificate connects");
    let report = planner.wait_for_server(Duration::from_secs(20)).expect("the reader gets the metrics");
    assert_eq!(report.model, "constant-velocity");

    // A certificate of another authority: no connection. No certificate at all: none either.
    assert!(as_participant("other-ca", "impostor").is_err(), "a certificate of another CA connected");
    let mut anonymous = client(&endpoint);
    anonymous.security.tls = Some(TlsFiles {
        certificate: PathBuf::new(),
        private_key: PathBuf::new(),
        ..tls_files(dir.path(), "ca", "planner", false)
    });
    assert!(RemoteSubscriber::new(&namespace, &anonymous).is_err(), "a client without a certificate connected");

    // A valid certificate whose name is granted nothing: nothing received, nothing injected.
    let rogue = as_participant("ca", "rogue").expect("a valid certificate connects");
    let (rogue_seen, rogue_answers) = observe(&rogue, &namespace, Duration::from_millis(500));
    assert!(rogue_seen.is_empty() && rogue_answers.is_empty(), "{rogue_seen:?} {rogue_answers:?}");
    let _queryable = spoof(rogue.session(), &namespace);
    let (seen, answers) = observe(&planner, &namespace, Duration::from_millis(500));
    assert!(!seen.is_empty() && !seen.contains(&SPOOFED_SEQUENCE), "{seen:?}");
    assert_eq!(answers.len(), 1, "{answers:?}");
}
