//! Subscribes over zenoh to the predictions of namespace `default` on a server at
//! `tcp/127.0.0.1:7447` (or the first and second arguments), asynchronously on tokio, and prints
//! the server's metrics every 50 sets.
//!
//! `cargo run -p cogtraj-client --example remote_subscriber [NAMESPACE] [ENDPOINT]`

use std::time::Duration;

use cogtraj_client::{RemoteSubscriber, ZenohEndpoints};

#[tokio::main(flavor = "multi_thread", worker_threads = 1)]
async fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let namespace = args.next().unwrap_or_else(|| "default".into());
    let endpoint = args.next().unwrap_or_else(|| "tcp/127.0.0.1:7447".into());
    let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(endpoint))?;
    for n in 1u64.. {
        match remote.recv_async().await {
            Ok(set) => println!(
                "frame {}: {} targets from {}",
                set.header.sequence,
                set.targets.len(),
                set.header.model.as_str()
            ),
            Err(error) => println!("refused: {error}"),
        }
        if n % 50 == 0 {
            let report = remote.metrics(Duration::from_secs(1))?;
            if let Some(e2e) = report.stage("end_to_end") {
                println!(
                    "server end to end: p50 {:.0} us, p99 {:.0} us over {} frames",
                    e2e.p50_us, e2e.p99_us, e2e.count
                );
            }
        }
    }
    Ok(())
}
