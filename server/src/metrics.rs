//! Latency histograms per stage and the counters, shared between the frame loop (which records)
//! and the zenoh metrics queryable (which reports).

use std::time::{Duration, Instant};

use cogtraj_proto::metrics::{Counters, MetricsReport, StageSummary};
use hdrhistogram::Histogram;

/// The stages timed for every frame, in report order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Stage {
    /// Taking the frame from shared memory, admission, scene update.
    Receive,
    /// The predictor's feature update.
    Features,
    /// The predictor's batched inference.
    Inference,
    /// Shared-memory and zenoh publication.
    Publish,
    /// From the frame's timestamp to the end of publication (wall clock).
    EndToEnd,
    /// Between frames: the work run ahead for the next ones ([`cogtraj_models::Predictor::prepare`];
    /// recorded when there was some, so its count is that of the preparations, not of frames).
    Ahead,
    /// Between frames: a stream's last 5 Hz step rehearsed before its next step frame
    /// ([`cogtraj_models::Predictor::rehearse`]; one record per spell of passes).
    Rehearsal,
}

thread_local! {
    /// The stage the frame loop on this thread is in (`None` outside `serve` and the work run
    /// ahead).
    static CURRENT: std::cell::Cell<Option<Stage>> = const { std::cell::Cell::new(None) };
}

/// The stage the server's frame loop is in on the calling thread (`Ahead` for the work it runs
/// ahead between frames), `None` otherwise between frames or on any other thread. It lets a profiler or a test's counting allocator attribute work to stages;
/// reading it never allocates.
pub fn current_stage() -> Option<Stage> {
    CURRENT.with(std::cell::Cell::get)
}

/// Marks the calling thread as being in `stage` (`None`: between frames).
pub(crate) fn enter(stage: Option<Stage>) {
    CURRENT.with(|c| c.set(stage));
}

impl Stage {
    /// Every stage, in report order.
    pub const ALL: [Stage; 7] = [
        Stage::Receive,
        Stage::Features,
        Stage::Inference,
        Stage::Publish,
        Stage::EndToEnd,
        Stage::Ahead,
        Stage::Rehearsal,
    ];

    /// The stage's name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Receive => "receive",
            Stage::Features => "features",
            Stage::Inference => "inference",
            Stage::Publish => "publish",
            Stage::EndToEnd => "end_to_end",
            Stage::Ahead => "ahead",
            Stage::Rehearsal => "rehearsal",
        }
    }
}

/// Largest latency a histogram records, nanoseconds (one minute); larger values are clamped.
const MAX_TRACKED_NS: u64 = 60_000_000_000;

/// A latency histogram in nanoseconds with 3 significant digits, from 1 ns to one minute.
pub fn latency_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, MAX_TRACKED_NS, 3).expect("static histogram bounds are valid")
}

/// Records one latency, clamped into the histogram's range.
pub fn record_ns(histogram: &mut Histogram<u64>, ns: u64) {
    // Clamped to the bounds, so `record` cannot fail.
    let _ = histogram.record(ns.clamp(1, MAX_TRACKED_NS));
}

/// p50, p90, p99, p99.9 and max of a nanosecond histogram, in microseconds.
pub fn summarize(stage: &str, histogram: &Histogram<u64>) -> StageSummary {
    let us = |ns: u64| ns as f64 / 1_000.0;
    StageSummary {
        stage: stage.to_owned(),
        count: histogram.len(),
        p50_us: us(histogram.value_at_quantile(0.50)),
        p90_us: us(histogram.value_at_quantile(0.90)),
        p99_us: us(histogram.value_at_quantile(0.99)),
        p999_us: us(histogram.value_at_quantile(0.999)),
        max_us: us(histogram.max()),
    }
}

/// Everything the metrics report is made of.
#[derive(Debug)]
pub struct Metrics {
    started: Instant,
    model: String,
    histograms: [Histogram<u64>; Stage::ALL.len()],
    /// What was received, answered and refused.
    pub counters: Counters,
    /// Streams with a live scene.
    pub streams: usize,
    /// Agents tracked over all streams.
    pub agents: usize,
}

impl Metrics {
    /// Empty metrics for a server running `model`.
    pub fn new(model: &str) -> Self {
        Self {
            started: Instant::now(),
            model: model.to_owned(),
            histograms: Stage::ALL.map(|_| latency_histogram()),
            counters: Counters::default(),
            streams: 0,
            agents: 0,
        }
    }

    /// Records the time one stage took for one frame.
    pub fn record(&mut self, stage: Stage, elapsed: Duration) {
        let ns = u64::try_from(elapsed.as_nanos()).unwrap_or(u64::MAX);
        record_ns(&mut self.histograms[stage as usize], ns);
    }

    /// A snapshot of everything.
    pub fn report(&self) -> MetricsReport {
        MetricsReport {
            model: self.model.clone(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            streams: self.streams,
            agents: self.agents,
            counters: self.counters,
            stages: Stage::ALL.iter().map(|s| summarize(s.name(), &self.histograms[*s as usize])).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 1..=1000 us recorded once each: the median is 500 us and p99 is 990 us, within the
    /// histogram's 3 significant digits.
    #[test]
    fn percentiles_come_out_in_microseconds() {
        let mut m = Metrics::new("m");
        for us in 1..=1000u64 {
            m.record(Stage::Inference, Duration::from_micros(us));
        }
        let report = m.report();
        let s = report.stage("inference").unwrap();
        assert_eq!(s.count, 1000);
        assert!((s.p50_us - 500.0).abs() < 1.0, "{}", s.p50_us);
        assert!((s.p99_us - 990.0).abs() < 1.0, "{}", s.p99_us);
        assert!((s.max_us - 1000.0).abs() < 1.0, "{}", s.max_us);
        assert_eq!(report.stage("receive").unwrap().count, 0);
    }
}
