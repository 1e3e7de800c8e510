//! How long a pinned helper thread takes to start a job after an idle gap:
//! `cargo run --release -p cogtraj-perf --example helper_wake`. Pins this thread to the first
//! allowed CPU and the helper to the last (as the server does by default), then for each gap (0
//! to 100 ms of sleep between joins) joins a 50 us job on this thread with an empty one on the
//! helper and prints the medians and 90th percentiles of the join and of the helper's start.
//! (`docs/performance.md`, "Waking the helper", says what it showed and what was tried.)

use std::time::{Duration, Instant};

use cogtraj_models::helper::{Helper, allowed_cpus, pin_current_thread, pin_helpers_to};

fn main() -> anyhow::Result<()> {
    let cpus = allowed_cpus();
    if let (Some(&first), Some(&last)) = (cpus.first(), cpus.last())
        && first != last
    {
        pin_helpers_to(Some(last));
        pin_current_thread(first)?;
    }
    let mut helper = Helper::new()?;
    for gap_us in [0u64, 20, 100, 1_000, 100_000] {
        let rounds = if gap_us >= 100_000 { 30 } else { 300 };
        let (mut joins, mut starts) = (Vec::with_capacity(rounds), Vec::with_capacity(rounds));
        for _ in 0..rounds {
            std::thread::sleep(Duration::from_micros(gap_us));
            let t = Instant::now();
            let mut started = Duration::ZERO;
            helper.join(
                || {
                    let busy = Instant::now();
                    while busy.elapsed() < Duration::from_micros(50) {}
                },
                || started = t.elapsed(),
            );
            joins.push(t.elapsed().as_secs_f64() * 1e6);
            starts.push(started.as_secs_f64() * 1e6);
        }
        let at = |v: &mut Vec<f64>, q: f64| {
            v.sort_by(f64::total_cmp);
            v[((v.len() - 1) as f64 * q) as usize]
        };
        println!(
            "gap {gap_us:>6} us: join of a 50 us job {:.1} us (p90 {:.1}); helper started after {:.1} us (p90 {:.1})",
            at(&mut joins, 0.5),
            at(&mut joins, 0.9),
            at(&mut starts, 0.5),
            at(&mut starts, 0.9)
        );
    }
    Ok(())
}
