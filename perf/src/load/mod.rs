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

/// The whole guest's CPU time so far, from the first line of `/proc/stat`: what a shared
/// virtual machine's host took away is in it ([`HostTicks::steal_share`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HostTicks {
    /// Time every CPU ran or wanted to run (user, nice, system, irq, softirq and steal; not
    /// idle or iowait), clock ticks.
    pub wanted: u64,
    /// Steal: time this guest's CPUs wanted to run while the hypervisor ran something else.
    pub steal: u64,
}

impl HostTicks {
    /// The current reading (`None` where `/proc/stat` is missing or not as Linux writes it).
    pub fn now() -> Option<HostTicks> {
        HostTicks::parse(&std::fs::read_to_string("/proc/stat").ok()?)
    }

    /// The reading in the text of `/proc/stat` (its `cpu` line, the sum over the CPUs).
    pub fn parse(stat: &str) -> Option<HostTicks> {
        let fields = stat.lines().next()?.strip_prefix("cpu ")?;
        let ticks: Vec<u64> = fields.split_whitespace().take(8).map(str::parse).collect::<Result<_, _>>().ok()?;
        let [user, nice, system, _idle, _iowait, irq, softirq, steal] = ticks[..] else { return None };
        Some(HostTicks { wanted: user + nice + system + irq + softirq + steal, steal })
    }

    /// The share of the time the CPUs wanted to run that the host stole, between `before` and
    /// this reading, 0 to 1 (`None` when they wanted none). Idle time is left out, so a server
    /// idle between frames is not diluted: a benchmark that lost a tenth of its time this way
    /// measured the neighbours as much as itself.
    pub fn steal_share(&self, before: &HostTicks) -> Option<f64> {
        let wanted = self.wanted.checked_sub(before.wanted).filter(|&t| t > 0)?;
        Some(self.steal.saturating_sub(before.steal) as f64 / wanted as f64)
    }

    /// The share stolen since `before`, a reading taken earlier (`None` if either is missing).
    pub fn steal_since(before: Option<HostTicks>) -> Option<f64> {
        before.zip(HostTicks::now()).and_then(|(b, a)| a.steal_share(&b))
    }
}

/// The host's steal over `f` (see [`HostTicks::steal_share`]), with `f`'s result.
pub fn with_steal<T>(f: impl FnOnce() -> T) -> (T, Option<f64>) {
    let before = HostTicks::now();
    let out = f();
    (out, HostTicks::steal_since(before))
}

/// A steal share as a report prints it: `12.3 %`, or `unknown`.
pub fn steal_percent(share: Option<f64>) -> String {
    share.map_or("unknown".into(), |s| format!("{:.1} %", s * 100.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two readings: 1,000 ticks wanted in between (user 600, system 100, steal 300), idle
    /// left out.
    #[test]
    fn the_steal_share_comes_from_the_cpu_line() {
        let before = HostTicks::parse("cpu  1000 0 100 5000 10 0 0 100 0 0\ncpu0 1 2 3\n").unwrap();
        let after = HostTicks::parse("cpu  1600 0 200 6000 20 0 0 400 0 0\n").unwrap();
        assert_eq!(before, HostTicks { wanted: 1200, steal: 100 });
        let share = after.steal_share(&before).unwrap();
        assert!((share - 0.3).abs() < 1e-9, "{share}");
        assert_eq!(after.steal_share(&after), None, "no time passed");
        assert_eq!(steal_percent(Some(share)), "30.0 %");
        // Old kernels without the steal column, and foreign text, give no reading.
        assert_eq!(HostTicks::parse("cpu  1 2 3 4\n"), None);
        assert_eq!(HostTicks::parse("intr 1 2 3 4 5 6 7 8\n"), None);
    }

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
