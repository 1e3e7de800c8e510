//! A digest of every number the features stage computes on the demo's highway, to check that a
//! change meant to keep them does, bit for bit: `cargo run --release -p cogtraj-perf --example
//! features_digest -- [AGENTS] [ROAD_M]` (defaults: 100 agents on 6 m of road each) prints one
//! 64-bit hash, to compare between two commits. It hashes, at each of 100 steps of 5 Hz (frames
//! at 10 Hz), every agent's window as the offline path assembles it and, as the server reads
//! them, each of its slots' pair features and its agents' own features (with std's `DefaultHasher`,
//! whose output is fixed for one toolchain).

use std::hash::{DefaultHasher, Hash, Hasher};

use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::data::windows::State;
use cogtraj_models::features::stream::{STEP_NS, StreamFeatures};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let agents: u32 = args.first().map_or(Ok(100), |a| a.parse())?;
    let road_length: f32 = args.get(1).map_or(Ok(6.0 * agents as f32), |a| a.parse())?;
    let mut highway = HighwayScene::new(HighwayConfig { vehicles: agents, road_length, ..HighwayConfig::default() });
    let mut stream = StreamFeatures::new(STEP_NS / 2).with_capacity(agents as usize);
    let (mut hash, mut states, mut slots) = (DefaultHasher::new(), Vec::new(), Vec::new());
    for k in 0..200 {
        highway.step(0.1);
        states.clear();
        states.extend(highway.agents().map(|a| (a.id, State::from(a))));
        if stream.observe(10 * STEP_NS + k * STEP_NS / 2, &states)? == 0 {
            continue;
        }
        let features = stream.features();
        for &(id, _) in &states {
            let w = features.window(id)?;
            let assembled = [&w.present, &w.safety, &w.behaviour, &w.deltas, &w.relative];
            assembled.into_iter().flatten().for_each(|x| x.to_bits().hash(&mut hash));
            features.slot_features(id, &mut slots)?;
            for slot in &slots {
                let own = features.own_features(slot);
                let served =
                    own.present.iter().chain(own.behaviour.iter().flatten()).chain(own.deltas.iter().flatten());
                served.chain(slot.pair.safety.iter().flatten()).for_each(|x| x.to_bits().hash(&mut hash));
            }
        }
    }
    println!("{:016x}", hash.finish());
    Ok(())
}
