//! Reads prediction sets from shared memory in namespace `default` (or the first argument) and
//! prints, for each, the most likely position of its first target 5 s ahead.
//!
//! `cargo run -p cogtraj-client --example planner [NAMESPACE]`

use std::time::Duration;

use cogtraj_client::PlannerSubscriber;
use cogtraj_proto::now_ns;

fn main() -> anyhow::Result<()> {
    let namespace = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let planner = PlannerSubscriber::new(&namespace)?;
    loop {
        let Some(set) = planner.receive_timeout(Duration::from_secs(1))? else {
            println!("no predictions for 1 s (is the server running on namespace {namespace:?}?)");
            continue;
        };
        let header = set.header();
        let latency_us = now_ns().saturating_sub(header.frame_timestamp_ns) as f64 / 1e3;
        let first = set.targets().first().and_then(|t| t.most_likely().map(|m| (t.agent_id, m[24])));
        match first {
            Some((id, at_5s)) => println!(
                "frame {} ({} targets, {latency_us:.0} us after perception): agent {id} in 5 s at s = {:.1} m, d = {:.2} m (sigma {:.1} m)",
                header.sequence, header.target_count, at_5s.mu_s, at_5s.mu_d, at_5s.sigma_s
            ),
            None => println!("frame {}: no targets", header.sequence),
        }
    }
}
