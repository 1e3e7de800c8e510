//! Publishes a synthetic highway of 40 vehicles at 10 Hz into namespace `default` (or the first
//! argument) until interrupted: a stand-in for a perception stack.
//!
//! `cargo run -p cogtraj-client --example perception_replay [NAMESPACE]`

use std::time::{Duration, Instant};

use cogtraj_client::{HighwayConfig, HighwayScene, PerceptionPublisher};

fn main() -> anyhow::Result<()> {
    let namespace = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let mut perception = PerceptionPublisher::new(&namespace, 0)?;
    let mut scene = HighwayScene::new(HighwayConfig::default());
    let period = Duration::from_millis(100);
    let start = Instant::now();
    for k in 0u32.. {
        if let Some(wait) = (start + period * k).checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        scene.step(period.as_secs_f32());
        let mut frame = perception.loan()?;
        for agent in scene.agents() {
            frame.push(*agent)?;
        }
        let sequence = frame.send()?;
        if sequence % 50 == 0 {
            println!("sent frame {sequence} with {} agents", scene.agents().len());
        }
    }
    Ok(())
}
