//! The server's metrics report, answered on the zenoh queryable `cogtraj/<namespace>/metrics`
//! as JSON so any zenoh tool can read it.

use serde::{Deserialize, Serialize};

/// Latency percentiles of one stage, microseconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StageSummary {
    /// Stage name: `receive`, `features`, `inference`, `publish`, `end_to_end`, `ahead` (the
    /// work run ahead between frames) or `rehearsal` (the last 5 Hz step rehearsed before the
    /// next step frame).
    pub stage: String,
    /// Frames recorded (for `ahead`: the times there was work to run ahead; for `rehearsal`:
    /// the spells of rehearsing).
    pub count: u64,
    /// Median, microseconds.
    pub p50_us: f64,
    /// 90th percentile, microseconds.
    pub p90_us: f64,
    /// 99th percentile, microseconds.
    pub p99_us: f64,
    /// 99.9th percentile, microseconds.
    pub p999_us: f64,
    /// Largest value, microseconds.
    pub max_us: f64,
}

/// Counters of what the server received, answered and refused since it started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Counters {
    /// Frames taken from shared memory.
    pub frames_received: u64,
    /// Frames that never reached the server: gaps in a stream's sequence numbers (a frame
    /// overwritten in a full shared-memory buffer, or lost before it). A sequence that goes back
    /// (a restarted perception process) starts the count again from there.
    #[serde(default)]
    pub frames_missed: u64,
    /// Prediction sets published to shared memory.
    pub frames_answered: u64,
    /// Frames refused whole because their agent or target count exceeds the capacity.
    pub frames_over_capacity: u64,
    /// Frames refused whole because their timestamp is not after the stream's previous frame.
    pub frames_time_backwards: u64,
    /// Frames refused whole because their timestamp is more than 5 s ahead of the server's clock.
    #[serde(default)]
    pub frames_clock_ahead: u64,
    /// Streams started afresh because several frames in a row came behind their last time (the
    /// stream's clock was set back, or another sender uses its id): see the server's docs.
    #[serde(default)]
    pub streams_reset: u64,
    /// Frames refused whole because their target mode is unknown.
    pub frames_bad_target_mode: u64,
    /// Frames refused whole because the server already tracks its maximum number of streams.
    pub frames_too_many_streams: u64,
    /// Agents dropped because a state value was NaN or infinite.
    pub agents_non_finite: u64,
    /// Agents dropped because their id appeared more than once in the frame (every copy is dropped).
    pub agents_duplicate_id: u64,
    /// Agents dropped because their kind byte names no kind.
    pub agents_unknown_kind: u64,
    /// Requested target ids that were not among the frame's valid agents.
    pub targets_unknown: u64,
    /// Requested target ids listed more than once in a frame (the repeats are skipped).
    pub targets_repeated: u64,
    /// Agents evicted after being unseen for longer than the eviction time.
    pub agents_evicted: u64,
    /// Targets the model could not answer itself, answered by constant velocity instead (for
    /// the cognitive model: a target new since the last 5 Hz step, or whose window could not be
    /// built).
    #[serde(default)]
    pub targets_fallback: u64,
    /// Frames whose set could not be sent on some transport: prediction failed, shared memory
    /// refused it, or the zenoh side was behind or stopped.
    pub publish_failures: u64,
}

/// A snapshot of the server's metrics.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MetricsReport {
    /// The predictor's model id.
    pub model: String,
    /// Seconds since the server started.
    pub uptime_s: f64,
    /// Streams with a live scene.
    pub streams: usize,
    /// Agents tracked over all streams.
    pub agents: usize,
    /// What was received, answered and refused.
    pub counters: Counters,
    /// Per-stage latency, in the order receive, features, inference, publish, end_to_end, ahead,
    /// rehearsal.
    pub stages: Vec<StageSummary>,
}

impl MetricsReport {
    /// The summary of one stage by name.
    pub fn stage(&self, name: &str) -> Option<&StageSummary> {
        self.stages.iter().find(|s| s.stage == name)
    }
}
