//! Where the harness's agents come from: the synthetic highway (no setup) or recorded tracks
//! (SUMO dataset caches, NGSIM CSV, CommonRoad XML, HighD) through the project's own loaders.
//!
//! A recording is replayed in real time whatever the frame rate: the frame at `t` seconds into
//! the run shows every vehicle at `t` into the recording, linearly interpolated between its 5 Hz
//! grid steps, so positions, velocities and timestamps agree at 10 or 1000 frames/s. When a
//! recording ends it starts again with new vehicle ids (a loop is new traffic to the server, not
//! a jump of the same cars). When it has fewer vehicles than asked for, copies of it are tiled
//! along the road (each copy further down by the recording's length plus 100 m, at a time offset,
//! with ids of its own), so 256 agents can be replayed from a recording of 60.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use cogtraj_client::{HighwayConfig, HighwayScene};
use cogtraj_models::data::windows::{STEP_S, Scenes, resample};
use cogtraj_models::data::{cache, read_path};
use cogtraj_proto::AgentState;
use serde::{Deserialize, Serialize};

/// What a stream replays.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum TrafficSource {
    /// [`HighwayScene`]: a 5-lane synthetic highway, seeded per stream.
    Synthetic,
    /// A file or directory the loaders read: `.cgds` dataset cache, NGSIM `.csv`, CommonRoad
    /// `.xml` (or a directory of them), a HighD directory.
    Recorded(PathBuf),
}

impl TrafficSource {
    /// `synthetic`, or a path.
    pub fn parse(text: &str) -> Self {
        if text == "synthetic" { Self::Synthetic } else { Self::Recorded(PathBuf::from(text)) }
    }

    /// Loads what the streams will share: nothing for the synthetic highway, the recordings on
    /// the 5 Hz grid otherwise.
    ///
    /// # Errors
    /// When the path cannot be read or holds no vehicle.
    pub fn load(&self) -> anyhow::Result<Recordings> {
        let TrafficSource::Recorded(path) = self else { return Ok(Recordings(Vec::new())) };
        let scenes = load_scenes(path)?;
        let scenes: Vec<Scenes> = scenes.into_iter().filter(|s| !s.agents.is_empty()).collect();
        if scenes.is_empty() {
            bail!("{} holds no vehicle to replay", path.display());
        }
        Ok(Recordings(scenes))
    }
}

fn load_scenes(path: &Path) -> anyhow::Result<Vec<Scenes>> {
    if path.extension().and_then(|e| e.to_str()) == Some(cache::EXTENSION) {
        return Ok(cache::load(path).with_context(|| format!("reading {}", path.display()))?.scenes);
    }
    let recordings = read_path(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(recordings.iter().map(resample).collect())
}

/// Recordings on the 5 Hz grid, shared by the streams (empty for the synthetic highway).
#[derive(Debug, Clone)]
pub struct Recordings(Vec<Scenes>);

/// The agents of one stream, frame after frame.
pub struct Traffic {
    inner: Inner,
    agents: usize,
}

enum Inner {
    Synthetic(Box<HighwayScene>),
    Recorded { scenes: Scenes, first: i64, steps: i64, length_m: f32 },
}

impl Traffic {
    /// The traffic of stream `stream`: `agents` vehicles per frame, from `recordings` (stream
    /// `k` replays recording `k mod count`, so streams differ), or the synthetic highway seeded
    /// with `seed + stream`.
    pub fn new(recordings: &Recordings, stream: u32, agents: usize, seed: u64) -> Self {
        let inner = match recordings.0.get(stream as usize % recordings.0.len().max(1)) {
            None => Inner::Synthetic(Box::new(HighwayScene::new(HighwayConfig {
                vehicles: agents as u32,
                seed: seed + u64::from(stream),
                road_length: (agents as f32 * 8.0).max(400.0),
                ..HighwayConfig::default()
            }))),
            Some(scenes) => {
                let first = scenes.agents.iter().map(|a| a.first_step).min().unwrap_or(0);
                let last = scenes.agents.iter().map(|a| a.first_step + a.states.len() as i64).max().unwrap_or(1);
                let (lo, hi) = scenes
                    .agents
                    .iter()
                    .flat_map(|a| a.states.iter().map(|s| s.s))
                    .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), s| (lo.min(s), hi.max(s)));
                Inner::Recorded { scenes: scenes.clone(), first, steps: (last - first).max(2), length_m: hi - lo }
            }
        };
        Self { inner, agents }
    }

    /// The agents at `t` seconds into the run (`dt` after the previous call), into `out`
    /// (cleared first): at most the configured number, each id once.
    pub fn frame(&mut self, t: f64, dt: f64, out: &mut Vec<AgentState>) {
        out.clear();
        match &mut self.inner {
            Inner::Synthetic(scene) => {
                scene.step(dt as f32);
                out.extend(scene.agents().take(self.agents).copied());
            }
            Inner::Recorded { scenes, first, steps, length_m } => {
                let span = *steps - 1;
                for tile in 0.. {
                    // Each copy runs at its own offset in the recording.
                    let position = t / STEP_S + (tile as f64) * (span as f64) * 0.37;
                    let lap = (position / span as f64).floor();
                    let within = position - lap * span as f64;
                    let (k, w) = (within.floor() as i64, (within - within.floor()) as f32);
                    let before = out.len();
                    for a in &scenes.agents {
                        let (Some(s0), Some(s1)) = (a.at(*first + k), a.at(*first + k + 1)) else { continue };
                        let s = s0.lerp(s1, w);
                        let id = (lap as u32 % 100) * 20_000_000 + (tile as u32) * 1_000_000 + a.vehicle % 1_000_000;
                        let mut agent = AgentState::new(id, a.kind)
                            .with_position(s.s + tile as f32 * (*length_m + 100.0), s.d)
                            .with_velocity(s.v_s, s.v_d)
                            .with_acceleration(s.a_s, s.a_d)
                            .with_lane(s.lane);
                        (agent.length, agent.width) = (a.length, a.width);
                        out.push(agent);
                        if out.len() == self.agents {
                            return;
                        }
                    }
                    // A recording empty at this time (or 20 copies deep) gives what it has.
                    if out.len() == before || tile == 19 {
                        return;
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use cogtraj_models::data::windows::Agent;
    use cogtraj_models::data::{Source, State};
    use cogtraj_proto::AgentKind;

    fn recording(vehicles: u32) -> Recordings {
        let agents = (0..vehicles)
            .map(|v| Agent {
                vehicle: v,
                kind: AgentKind::Human,
                profile: None,
                length: 4.0,
                width: 2.0,
                first_step: 0,
                states: (0..50)
                    .map(|k| State { s: 10.0 * v as f32 + 4.0 * k as f32, v_s: 20.0, ..State::default() })
                    .collect(),
            })
            .collect();
        Recordings(vec![Scenes { name: "r".into(), source: Source::Ngsim, agents }])
    }

    /// Half way between two 5 Hz steps a vehicle is half way between its two positions.
    #[test]
    fn recorded_states_are_interpolated_in_real_time() {
        let mut traffic = Traffic::new(&recording(3), 0, 3, 0);
        let mut out = Vec::new();
        traffic.frame(0.1, 0.1, &mut out);
        assert_eq!(out.len(), 3);
        assert!((out[1].s - (10.0 + 2.0)).abs() < 1e-4, "{}", out[1].s);
    }

    /// Ten vehicles tiled to 25: unique ids, the copies further down the road.
    #[test]
    fn a_small_recording_is_tiled_to_the_agents_asked_for() {
        let mut traffic = Traffic::new(&recording(10), 0, 25, 0);
        let mut out = Vec::new();
        traffic.frame(1.0, 0.1, &mut out);
        assert_eq!(out.len(), 25);
        let mut ids: Vec<u32> = out.iter().map(|a| a.id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids.len(), 25, "ids are unique");
        assert!(out[20].s > out[9].s + 100.0);
    }

    #[test]
    fn the_synthetic_highway_needs_no_files() {
        let recordings = TrafficSource::Synthetic.load().unwrap();
        let mut traffic = Traffic::new(&recordings, 1, 40, 7);
        let mut out = Vec::new();
        traffic.frame(0.1, 0.1, &mut out);
        assert_eq!(out.len(), 40);
    }

    #[test]
    fn a_missing_recording_is_a_clear_error() {
        let err = TrafficSource::parse("/nonexistent/tracks.csv").load().unwrap_err();
        assert!(format!("{err:#}").contains("/nonexistent/tracks.csv"), "{err:#}");
    }
}
