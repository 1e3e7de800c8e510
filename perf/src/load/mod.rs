//! The load-test harness behind `cogtraj-perf`: recorded or synthetic traffic replayed into a
//! real server at a fixed schedule, latency corrected for coordinated omission, sweeps, a
//! capacity search and a report (JSON, markdown, PNG).
//!
//! - [`traffic`]: what the perception streams send;
//! - [`run`]: one load point, start to finish;
//! - [`search`]: sweeps over one dimension and the capacity search;
//! - [`report`]: the JSON, the markdown and the plots.

pub mod report;
pub mod run;
pub mod search;
pub mod traffic;

pub use cogtraj_proto::metrics::StageSummary;

/// The percentiles of `values_ns` (nanoseconds) as a [`StageSummary`] named `name`
/// (microseconds), by an HdrHistogram of 3 significant digits; all zero for an empty series.
pub fn summary_ns(name: &str, values_ns: &[u64]) -> StageSummary {
    let mut h: hdrhistogram::Histogram<u64> =
        hdrhistogram::Histogram::new_with_bounds(1, 600_000_000_000, 3).expect("valid bounds");
    for &v in values_ns {
        h.saturating_record(v.max(1));
    }
    let at = |q: f64| if h.is_empty() { 0.0 } else { h.value_at_quantile(q) as f64 * 1e-3 };
    StageSummary {
        stage: name.to_owned(),
        count: h.len(),
        p50_us: at(0.5),
        p90_us: at(0.9),
        p99_us: at(0.99),
        p999_us: at(0.999),
        max_us: if h.is_empty() { 0.0 } else { h.max() as f64 * 1e-3 },
    }
}

/// CPU seconds (user + system) this process has used.
pub fn cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes the struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: RUSAGE_SELF with a valid pointer.
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } != 0 {
        return f64::NAN;
    }
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(usage.ru_utime) + t(usage.ru_stime)
}

/// CPU seconds (user + system) process `pid` has used, from `/proc/<pid>/stat`.
pub fn process_cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // Fields after the command name (which may hold spaces) start after the last ')'.
    let rest = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = rest.split_whitespace().collect();
    let (utime, stime): (f64, f64) = (fields.get(11)?.parse().ok()?, fields.get(12)?.parse().ok()?);
    // SAFETY: sysconf has no preconditions.
    let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    Some((utime + stime) / ticks)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_a_known_series() {
        let values: Vec<u64> = (1..=1000).map(|k| k * 1000).collect();
        let s = summary_ns("x", &values);
        assert_eq!(s.count, 1000);
        assert!((s.p50_us - 500.0).abs() <= 1.0 && (s.p99_us - 990.0).abs() <= 1.0, "{s:?}");
        assert_eq!(summary_ns("empty", &[]).p99_us, 0.0);
    }

    #[test]
    fn this_process_uses_some_cpu() {
        let pid = std::process::id();
        assert!(cpu_seconds() >= 0.0);
        assert!(process_cpu_seconds(pid).is_some_and(|s| s >= 0.0));
    }
}
