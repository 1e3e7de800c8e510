//! Server configuration: [`RawConfig`] as read from TOML and flags, validated into
//! [`ServerConfig`], which is what the server runs with.
//!
//! The documented defaults live in `config/default.toml`, which is compiled into the binary
//! ([`DEFAULT_CONFIG_TOML`]) and printed by `cogtraj-server config`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use cogtraj_client::services::ServiceLimits;
use cogtraj_client::{AccessControl, TlsFiles, ZenohEndpoints, ZenohMode, ZenohSecurity};
pub use cogtraj_models::cognitive::Backend;
pub use cogtraj_models::engine::Precision;
use cogtraj_proto::names;
use serde::Deserialize;

/// Most ports of a kind a service may be configured for.
const MAX_PORTS: usize = 256;

/// Most samples a subscriber may be configured to buffer.
const MAX_BUFFER: usize = 1024;

/// The default configuration file, with a comment on every key.
pub const DEFAULT_CONFIG_TOML: &str = include_str!("../config/default.toml");

/// How the server waits for new frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// Sleep in an iceoryx2 WaitSet until perception's event arrives.
    Waitset,
    /// Spin on the subscriber: lowest latency, one core busy.
    BusyPoll,
}

/// Which predictor serves the frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum ModelChoice {
    /// [`cogtraj_models::Extrapolation::constant_velocity`].
    ConstantVelocity,
    /// [`cogtraj_models::Extrapolation::constant_acceleration`].
    ConstantAcceleration,
    /// The cognitive network ([`cogtraj_models::CognitivePredictor`]).
    Cognitive,
}

/// Microseconds after a frame served before the work run ahead starts, by default: the
/// time a co-located planner takes to receive its answers (about 0.5 ms here), with margin.
pub const DEFAULT_RUN_AHEAD_DELAY_US: u64 = 2_000;

/// How long before an expected step frame the frame loop starts rehearsing the last step, by
/// default, microseconds: the last millisecond's passes were measured to bring the step back to
/// its back-to-back time, and the half millisecond more covers a frame that comes a little early.
pub const DEFAULT_REHEARSE_US: u64 = 1_500;

/// The longest `rehearse_us` accepted: half a 5 Hz step.
const MAX_REHEARSE_US: u64 = 100_000;

/// The longest `run_ahead_delay_us` accepted: one second.
const MAX_RUN_AHEAD_DELAY_US: u64 = 1_000_000;

/// The weights the server loads when the model is `cognitive` by default: the checkout's shipped
/// model (a path fixed at build time, so tests and the demo find it from any directory).
pub const SHIPPED_WEIGHTS: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/weights/cognitive");

/// How the cognitive model runs.
#[derive(Debug, Clone, PartialEq)]
pub struct CognitiveSpec {
    /// The weights directory (`model.json`, `model.safetensors`, `model.bpk`).
    pub weights: PathBuf,
    /// Engine or burn.
    pub backend: Backend,
    /// int8 or f32 (burn: f32 only).
    pub precision: Precision,
    /// Threads that share a frame's targets, in blocks of 8 taken in turn (1 or 2).
    pub threads: usize,
}

/// The `[zenoh]` table as written.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RawZenoh {
    /// Publish over zenoh at all.
    pub enabled: Option<bool>,
    /// Listen endpoints.
    pub listen: Option<Vec<String>>,
    /// Connect endpoints.
    pub connect: Option<Vec<String>>,
    /// Multicast scouting.
    pub multicast_scouting: Option<bool>,
    /// `peer`, `client` (behind a router) or `router`.
    pub mode: Option<ZenohMode>,
    /// zenoh's own JSON5 config file, the base the other keys are written over.
    pub config_file: Option<PathBuf>,
    /// `user:password` lines: who may connect; turns on access control.
    pub users_file: Option<PathBuf>,
    /// Users that may subscribe and query.
    pub readers: Option<Vec<String>>,
    /// Users that may also publish.
    pub publishers: Option<Vec<String>>,
    /// The server's own user, when it connects to a router that authenticates.
    pub user: Option<String>,
    /// That user's password.
    pub password: Option<String>,
    /// The `[zenoh.tls]` table: TLS on `tls/...` endpoints.
    pub tls: Option<TlsFiles>,
    /// Also publish each set as a ROS 2 message for `rmw_zenoh`.
    pub ros2: Option<bool>,
    /// The ROS 2 domain id of that output.
    pub ros2_domain: Option<u32>,
}

impl RawZenoh {
    /// Every key of `over` that is set, else this one's.
    fn overridden_by(self, o: RawZenoh) -> Self {
        Self {
            enabled: o.enabled.or(self.enabled),
            listen: o.listen.or(self.listen),
            connect: o.connect.or(self.connect),
            multicast_scouting: o.multicast_scouting.or(self.multicast_scouting),
            mode: o.mode.or(self.mode),
            config_file: o.config_file.or(self.config_file),
            users_file: o.users_file.or(self.users_file),
            readers: o.readers.or(self.readers),
            publishers: o.publishers.or(self.publishers),
            user: o.user.or(self.user),
            password: o.password.or(self.password),
            tls: o.tls.or(self.tls),
            ros2: o.ros2.or(self.ros2),
            ros2_domain: o.ros2_domain.or(self.ros2_domain),
        }
    }
}

/// The `[limits]` table as written: the limits of the namespace's shared-memory services.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RawLimits {
    /// Perception publishers (processes) per namespace.
    pub perception_publishers: Option<usize>,
    /// Subscribers per service (planners, recorders).
    pub subscribers: Option<usize>,
    /// Prediction sets each planner subscriber buffers.
    pub planner_buffer: Option<usize>,
}

impl RawLimits {
    /// Every key of `over` that is set, else this one's.
    fn overridden_by(self, o: RawLimits) -> Self {
        Self {
            perception_publishers: o.perception_publishers.or(self.perception_publishers),
            subscribers: o.subscribers.or(self.subscribers),
            planner_buffer: o.planner_buffer.or(self.planner_buffer),
        }
    }
}

/// The configuration as written in a TOML file or given by flags: every key optional.
#[derive(Debug, Clone, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RawConfig {
    /// See `config/default.toml` for every key.
    pub namespace: Option<String>,
    /// Wait mode.
    pub wait: Option<WaitMode>,
    /// Predictor.
    pub model: Option<ModelChoice>,
    /// The cognitive model's weights directory (empty: the shipped weights).
    pub weights: Option<PathBuf>,
    /// The cognitive model's backend.
    pub backend: Option<Backend>,
    /// The cognitive model's precision.
    pub precision: Option<Precision>,
    /// Threads of the engine.
    pub engine_threads: Option<usize>,
    /// CPUs of the frame loop and of its helper threads: `[]` the last two this process may
    /// use, `[-1]` no pinning.
    pub cpus: Option<Vec<i64>>,
    /// Between frames, run ahead the work of the next frames that needs nothing from them.
    pub run_ahead: Option<bool>,
    /// How long after a frame served (the first since the work last ran), microseconds.
    pub run_ahead_delay_us: Option<u64>,
    /// How long before an expected step frame the last step is rehearsed, microseconds (0: not).
    pub rehearse_us: Option<u64>,
    /// Compute the cognitive features and scores.
    pub features: Option<bool>,
    /// Nominal perception frame period, milliseconds.
    pub frame_period_ms: Option<u64>,
    /// Frames of history per agent.
    pub history_frames: Option<usize>,
    /// Eviction time, milliseconds.
    pub evict_after_ms: Option<u64>,
    /// Most streams.
    pub max_streams: Option<usize>,
    /// Frames buffered per perception publisher.
    pub frame_buffer: Option<usize>,
    /// Log summary interval, seconds.
    pub log_interval_s: Option<f64>,
    /// The `[limits]` table.
    pub limits: Option<RawLimits>,
    /// The `[zenoh]` table.
    pub zenoh: Option<RawZenoh>,
}

/// Why a configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config file {path}: {source}")]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file is not valid TOML for this configuration.
    #[error("config file {path} is invalid: {source}")]
    Parse {
        /// The file.
        path: PathBuf,
        /// What the parser says, with line and column.
        source: Box<toml::de::Error>,
    },
    /// A value is out of its range.
    #[error("config key `{key}` is invalid: {reason}")]
    Invalid {
        /// The key.
        key: &'static str,
        /// Why.
        reason: String,
    },
}

impl RawConfig {
    /// The built-in defaults ([`DEFAULT_CONFIG_TOML`]).
    pub fn defaults() -> Self {
        toml::from_str(DEFAULT_CONFIG_TOML).expect("the built-in default config parses")
    }

    /// Reads a TOML file.
    ///
    /// # Errors
    /// [`ConfigError::Read`] when the file cannot be read, [`ConfigError::Parse`] when it is not
    /// valid (unknown keys included).
    pub fn from_file(path: &Path) -> Result<Self, ConfigError> {
        let text =
            std::fs::read_to_string(path).map_err(|source| ConfigError::Read { path: path.to_owned(), source })?;
        toml::from_str(&text).map_err(|source| ConfigError::Parse { path: path.to_owned(), source: Box::new(source) })
    }

    /// This configuration with every key that `over` sets taken from `over`.
    pub fn overridden_by(self, over: RawConfig) -> Self {
        let zenoh = match (self.zenoh, over.zenoh) {
            (Some(base), Some(o)) => Some(base.overridden_by(o)),
            (base, o) => o.or(base),
        };
        let limits = match (self.limits, over.limits) {
            (Some(base), Some(o)) => Some(base.overridden_by(o)),
            (base, o) => o.or(base),
        };
        Self {
            namespace: over.namespace.or(self.namespace),
            wait: over.wait.or(self.wait),
            model: over.model.or(self.model),
            weights: over.weights.or(self.weights),
            backend: over.backend.or(self.backend),
            precision: over.precision.or(self.precision),
            engine_threads: over.engine_threads.or(self.engine_threads),
            cpus: over.cpus.or(self.cpus),
            run_ahead: over.run_ahead.or(self.run_ahead),
            run_ahead_delay_us: over.run_ahead_delay_us.or(self.run_ahead_delay_us),
            rehearse_us: over.rehearse_us.or(self.rehearse_us),
            features: over.features.or(self.features),
            frame_period_ms: over.frame_period_ms.or(self.frame_period_ms),
            history_frames: over.history_frames.or(self.history_frames),
            evict_after_ms: over.evict_after_ms.or(self.evict_after_ms),
            max_streams: over.max_streams.or(self.max_streams),
            frame_buffer: over.frame_buffer.or(self.frame_buffer),
            log_interval_s: over.log_interval_s.or(self.log_interval_s),
            limits,
            zenoh,
        }
    }

    /// Checks every value and fills what is missing from the defaults.
    ///
    /// # Errors
    /// [`ConfigError::Invalid`] naming the first bad key.
    pub fn validate(self) -> Result<ServerConfig, ConfigError> {
        let d = Self::defaults();
        let full = d.overridden_by(self);
        let invalid = |key, reason: &str| ConfigError::Invalid { key, reason: reason.to_owned() };
        // The defaults set every key, so each `unwrap_or_default` below only guards the types.
        let namespace = full.namespace.unwrap_or_default();
        if !names::is_valid_namespace(&namespace) {
            return Err(invalid("namespace", "use 1 to 64 ASCII letters, digits, '-' or '_'"));
        }
        let history_frames = full.history_frames.unwrap_or_default();
        if !(2..=1024).contains(&history_frames) {
            return Err(invalid("history_frames", "must be between 2 and 1024"));
        }
        let evict_after_ms = full.evict_after_ms.unwrap_or_default();
        if evict_after_ms == 0 {
            return Err(invalid("evict_after_ms", "must be positive"));
        }
        let frame_period_ms = full.frame_period_ms.unwrap_or_default();
        if !(1..=10_000).contains(&frame_period_ms) {
            return Err(invalid("frame_period_ms", "must be between 1 and 10000"));
        }
        let max_streams = full.max_streams.unwrap_or_default();
        if !(1..=1024).contains(&max_streams) {
            return Err(invalid("max_streams", "must be between 1 and 1024"));
        }
        let frame_buffer = full.frame_buffer.unwrap_or_default();
        if !(1..=MAX_BUFFER).contains(&frame_buffer) {
            return Err(invalid("frame_buffer", "must be between 1 and 1024"));
        }
        let l = full.limits.unwrap_or_default();
        let default_limits = ServiceLimits::default();
        let limits = ServiceLimits {
            perception_publishers: l.perception_publishers.unwrap_or(default_limits.perception_publishers),
            subscribers: l.subscribers.unwrap_or(default_limits.subscribers),
            frame_buffer: frame_buffer.max(default_limits.frame_buffer),
            planner_buffer: l.planner_buffer.unwrap_or(default_limits.planner_buffer),
        };
        if !(1..=MAX_PORTS).contains(&limits.perception_publishers) {
            return Err(invalid("limits.perception_publishers", "must be between 1 and 256"));
        }
        if !(1..=MAX_PORTS).contains(&limits.subscribers) {
            return Err(invalid("limits.subscribers", "must be between 1 and 256"));
        }
        if !(1..=MAX_BUFFER).contains(&limits.planner_buffer) {
            return Err(invalid("limits.planner_buffer", "must be between 1 and 1024"));
        }
        let log_interval_s = full.log_interval_s.unwrap_or_default();
        if !(0.0..=86_400.0).contains(&log_interval_s) {
            return Err(invalid("log_interval_s", "must be between 0 and 86400 seconds"));
        }
        let z = full.zenoh.unwrap_or_default();
        let set = |path: Option<PathBuf>| path.filter(|p| !p.as_os_str().is_empty());
        let ros2_domain = z.ros2.unwrap_or(false).then(|| z.ros2_domain.unwrap_or(0));
        if ros2_domain.is_some_and(|d| d > 232) {
            return Err(invalid("zenoh.ros2_domain", "ROS 2 domain ids are 0 to 232"));
        }
        let users_file = set(z.users_file);
        let mutual = z.tls.as_ref().is_some_and(|t| t.mutual);
        let access = (users_file.is_some() || mutual).then(|| AccessControl {
            namespace: namespace.clone(),
            readers: z.readers.unwrap_or_default(),
            publishers: z.publishers.unwrap_or_default(),
        });
        let endpoints = ZenohEndpoints {
            listen: z.listen.unwrap_or_default(),
            connect: z.connect.unwrap_or_default(),
            multicast_scouting: z.multicast_scouting.unwrap_or_default(),
            mode: z.mode.unwrap_or_default(),
            config_file: set(z.config_file),
            security: ZenohSecurity {
                users_file,
                user: z.user.filter(|u| !u.is_empty()),
                password: z.password.filter(|p| !p.is_empty()),
                tls: z.tls,
                access,
            },
        };
        let zenoh_enabled = z.enabled.unwrap_or(true);
        if zenoh_enabled {
            endpoints.to_config().map_err(|e| ConfigError::Invalid { key: "zenoh", reason: e.to_string() })?;
        }
        let backend = full.backend.unwrap_or(Backend::Engine);
        let precision = full.precision.unwrap_or(Precision::Int8);
        if backend == Backend::Burn && precision == Precision::Int8 {
            return Err(invalid("precision", "the burn backend runs f32 only; use precision = \"f32\""));
        }
        let threads = full.engine_threads.unwrap_or(1);
        if !(1..=2).contains(&threads) {
            return Err(invalid("engine_threads", "must be 1 or 2"));
        }
        let delay_us = full.run_ahead_delay_us.unwrap_or(DEFAULT_RUN_AHEAD_DELAY_US);
        if delay_us > MAX_RUN_AHEAD_DELAY_US {
            return Err(invalid("run_ahead_delay_us", "must be at most 1000000 (one second)"));
        }
        let rehearse_us = full.rehearse_us.unwrap_or(DEFAULT_REHEARSE_US);
        if rehearse_us > MAX_REHEARSE_US {
            return Err(invalid("rehearse_us", "must be at most 100000 (half a 5 Hz step)"));
        }
        let cpus = pinning(&full.cpus.unwrap_or_default(), &cogtraj_models::helper::allowed_cpus())
            .map_err(|reason| invalid("cpus", &reason))?;
        let weights = full.weights.filter(|w| !w.as_os_str().is_empty()).unwrap_or_else(|| SHIPPED_WEIGHTS.into());
        let model = full.model.unwrap_or(ModelChoice::Cognitive);
        // The cognitive model reads the features, so it turns them on.
        let features = full.features.unwrap_or(false) || model == ModelChoice::Cognitive;
        Ok(ServerConfig {
            namespace,
            wait: full.wait.unwrap_or(WaitMode::Waitset),
            model,
            cognitive: CognitiveSpec { weights, backend, precision, threads },
            cpus,
            run_ahead: full.run_ahead.unwrap_or(true).then(|| Duration::from_micros(delay_us)),
            rehearse: (rehearse_us > 0).then(|| Duration::from_micros(rehearse_us)),
            features: features.then(|| Duration::from_millis(frame_period_ms)),
            history_frames,
            evict_after: Duration::from_millis(evict_after_ms),
            max_streams,
            frame_buffer,
            limits,
            log_interval: (log_interval_s > 0.0).then(|| Duration::from_secs_f64(log_interval_s)),
            zenoh: zenoh_enabled.then_some(endpoints),
            ros2_domain: ros2_domain.filter(|_| zenoh_enabled),
        })
    }
}

/// Where the server's threads run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pinning {
    /// The frame loop's CPU.
    pub frame_loop: usize,
    /// The CPU of the engine's helper and of the feature engine's shared helper.
    pub helpers: usize,
}

/// The `cpus` key against the CPUs this process may use (`allowed`, increasing; empty where
/// unknown): `[]` the last two allowed (none when fewer than two), `[-1]` none, `[a, b]` those,
/// which must differ and be allowed.
fn pinning(cpus: &[i64], allowed: &[usize]) -> Result<Option<Pinning>, String> {
    match cpus {
        [] => Ok(match allowed {
            [.., a, b] => Some(Pinning { frame_loop: *a, helpers: *b }),
            _ => None,
        }),
        [-1] => Ok(None),
        &[a, b] => {
            let cpu = |c: i64| {
                usize::try_from(c)
                    .ok()
                    .filter(|c| allowed.is_empty() || allowed.contains(c))
                    .ok_or_else(|| format!("CPU {c} is not one this process may use ({allowed:?})"))
            };
            let (frame_loop, helpers) = (cpu(a)?, cpu(b)?);
            if frame_loop == helpers {
                return Err("the frame loop and its helpers need two different CPUs".into());
            }
            Ok(Some(Pinning { frame_loop, helpers }))
        }
        _ => Err("use [] (the last two CPUs allowed), [-1] (no pinning) or [frame loop, helpers]".into()),
    }
}

/// The validated configuration the server runs with.
#[derive(Debug, Clone, PartialEq)]
pub struct ServerConfig {
    /// Namespace of the services and keys.
    pub namespace: String,
    /// How to wait for frames.
    pub wait: WaitMode,
    /// The predictor.
    pub model: ModelChoice,
    /// How the cognitive model runs (read only when `model` is `cognitive`).
    pub cognitive: CognitiveSpec,
    /// CPUs the frame loop and its helper threads are pinned to; `None`: not pinned.
    pub cpus: Option<Pinning>,
    /// How long after a frame served (the first since it last did) the frame loop runs ahead,
    /// while no frame waits, the work of the next frames that needs nothing from them
    /// ([`cogtraj_models::Predictor::prepare`]); `None`: it does not.
    pub run_ahead: Option<Duration>,
    /// How long before a stream's next expected step frame the frame loop rehearses the
    /// stream's last step, while no frame waits, until shortly before the frame is expected (see
    /// [`cogtraj_models::Predictor::rehearse`]); `None`: it does not.
    pub rehearse: Option<Duration>,
    /// `Some(frame period)`: compute the cognitive features and send the targets' scores.
    pub features: Option<Duration>,
    /// Raw frames of history per agent.
    pub history_frames: usize,
    /// Agents unseen (frame time) and streams silent (wall time) for longer are dropped.
    pub evict_after: Duration,
    /// Most streams served at once.
    pub max_streams: usize,
    /// Frames the server's subscriber holds per perception publisher before the oldest is
    /// overwritten (and counted as missed).
    pub frame_buffer: usize,
    /// The limits the server requires of its shared-memory services (and creates them with).
    pub limits: ServiceLimits,
    /// Interval of the log summary; `None`: no summary.
    pub log_interval: Option<Duration>,
    /// zenoh endpoints; `None`: zenoh off.
    pub zenoh: Option<ZenohEndpoints>,
    /// `Some(domain)`: also publish each set as a ROS 2 message for `rmw_zenoh` in that domain.
    pub ros2_domain: Option<u32>,
}

impl Default for ServerConfig {
    fn default() -> Self {
        RawConfig::default().validate().expect("the built-in default config is valid")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpus_pin_the_last_two_allowed_or_what_is_asked() {
        let pin = |frame_loop, helpers| Ok(Some(Pinning { frame_loop, helpers }));
        assert_eq!(pinning(&[], &[0, 1, 2, 3]), pin(2, 3));
        assert_eq!(pinning(&[], &[5]), Ok(None));
        assert_eq!(pinning(&[], &[]), Ok(None));
        assert_eq!(pinning(&[-1], &[0, 1]), Ok(None));
        assert_eq!(pinning(&[1, 0], &[0, 1]), pin(1, 0));
        assert!(pinning(&[1, 1], &[0, 1]).unwrap_err().contains("two different"));
        assert!(pinning(&[0, 7], &[0, 1]).unwrap_err().contains("CPU 7"));
        assert!(pinning(&[0, -3], &[0, 1]).unwrap_err().contains("CPU -3"));
        assert!(pinning(&[0, 1, 2], &[0, 1, 2]).is_err());
        let bad = RawConfig { cpus: Some(vec![0, 1 << 20]), ..RawConfig::default() }.validate().unwrap_err();
        assert!(matches!(bad, ConfigError::Invalid { key: "cpus", .. }), "{bad}");
    }

    #[test]
    fn the_default_file_gives_the_documented_defaults() {
        let c = ServerConfig::default();
        assert_eq!(c.namespace, "default");
        assert_eq!(c.wait, WaitMode::Waitset);
        assert_eq!(c.history_frames, 32);
        assert_eq!(c.model, ModelChoice::Cognitive);
        assert_eq!((c.cognitive.backend, c.cognitive.precision), (Backend::Engine, Precision::Int8));
        assert_eq!(c.cognitive.threads, 2);
        assert_eq!(c.run_ahead, Some(Duration::from_micros(DEFAULT_RUN_AHEAD_DELAY_US)));
        assert_eq!(c.rehearse, Some(Duration::from_micros(DEFAULT_REHEARSE_US)));
        assert!(c.cognitive.weights.join("model.json").is_file(), "{}", c.cognitive.weights.display());
        assert_eq!(c.features, Some(Duration::from_millis(100)), "the cognitive model turns the features on");
        assert_eq!(c.evict_after, Duration::from_secs(1));
        assert_eq!(c.max_streams, 16);
        assert_eq!(c.limits, ServiceLimits::default());
        assert_eq!(c.log_interval, Some(Duration::from_secs(10)));
        let z = c.zenoh.expect("zenoh on by default");
        assert_eq!(z.listen, ["tcp/127.0.0.1:7447"]);
        assert!(z.connect.is_empty());
        assert!(!z.multicast_scouting);
    }

    #[test]
    fn flags_override_the_file_key_by_key() {
        let file: RawConfig =
            toml::from_str("namespace = \"a\"\nmax_streams = 3\n[zenoh]\nconnect = [\"tcp/127.0.0.1:9\"]").unwrap();
        let flags = RawConfig {
            namespace: Some("b".into()),
            zenoh: Some(RawZenoh { listen: Some(vec![]), ..RawZenoh::default() }),
            ..RawConfig::default()
        };
        let c = file.overridden_by(flags).validate().unwrap();
        assert_eq!(c.namespace, "b");
        assert_eq!(c.max_streams, 3);
        let z = c.zenoh.unwrap();
        assert!(z.listen.is_empty());
        assert_eq!(z.connect, ["tcp/127.0.0.1:9"]);
    }

    #[test]
    fn rehearsing_is_turned_off_by_zero_and_set_in_microseconds() {
        let parse = |toml: &str| toml::from_str::<RawConfig>(toml).unwrap().validate().unwrap().rehearse;
        assert_eq!(parse("rehearse_us = 0"), None);
        assert_eq!(parse("rehearse_us = 2500"), Some(Duration::from_micros(2500)));
    }

    #[test]
    fn unknown_keys_are_refused_with_their_line() {
        let dir = std::env::temp_dir().join(format!("cogtraj-config-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.toml");
        std::fs::write(&path, "namespace = \"x\"\nmax_stream = 3\n").unwrap();
        let err = RawConfig::from_file(&path).unwrap_err().to_string();
        std::fs::remove_dir_all(&dir).unwrap();
        assert!(err.contains("bad.toml") && err.contains("max_stream") && err.contains("line 2"), "{err}");
    }

    #[test]
    fn a_missing_file_names_the_file() {
        let err = RawConfig::from_file(Path::new("/nonexistent/cogtraj.toml")).unwrap_err();
        assert!(err.to_string().contains("/nonexistent/cogtraj.toml"), "{err}");
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        for (toml, key) in [
            ("namespace = \"a/b\"", "namespace"),
            ("history_frames = 1", "history_frames"),
            ("evict_after_ms = 0", "evict_after_ms"),
            ("max_streams = 0", "max_streams"),
            ("frame_period_ms = 0", "frame_period_ms"),
            ("log_interval_s = -1.0", "log_interval_s"),
            ("log_interval_s = 1e20", "log_interval_s"),
            ("[zenoh]\nlisten = [\"nonsense\"]", "zenoh"),
            ("backend = \"burn\"\nprecision = \"int8\"", "precision"),
            ("engine_threads = 3", "engine_threads"),
            ("run_ahead_delay_us = 1000001", "run_ahead_delay_us"),
            ("rehearse_us = 100001", "rehearse_us"),
            ("frame_buffer = 0", "frame_buffer"),
            ("frame_buffer = 1025", "frame_buffer"),
            ("[limits]\nperception_publishers = 0", "limits.perception_publishers"),
            ("[limits]\nsubscribers = 257", "limits.subscribers"),
            ("[limits]\nplanner_buffer = 0", "limits.planner_buffer"),
        ] {
            let raw: RawConfig = toml::from_str(toml).unwrap();
            let err = raw.validate().unwrap_err();
            assert!(matches!(&err, ConfigError::Invalid { key: k, .. } if *k == key), "{toml}: {err}");
        }
    }
}
