//! Test participants, one process each: `testbed perception | planner | listener`.
//!
//! Each prints what it did on stdout, one line per event, for the test to compare:
//! - perception: `frame <seq> answered <ids>` or `frame <seq> refused <reason>` (what the server
//!   must do with the frame it just sent), then `done`;
//! - planner and listener: `ready`, then `set <seq> <ids>` per prediction set (listener also
//!   `refused <error>` per payload the codec refused, and `latency <seq> <ns>` when asked), then
//!   `done` after being idle.
//!
//! `<ids>` is a comma-separated, sorted list of target ids (`-` for none).

use std::time::{Duration, Instant};

use anyhow::Context;
use clap::{Parser, Subcommand};
use cogtraj_client::{
    ClientError, PerceptionPublisher, PlannerSubscriber, RemoteSubscriber, ZenohEndpoints, ZenohMode,
};
use cogtraj_proto::{AGENT_CAPACITY, AgentKind, AgentState};

#[derive(Parser)]
struct Cli {
    #[command(subcommand)]
    role: Role,
}

#[derive(Subcommand)]
enum Role {
    /// Send frames of a few agents, with one kind of bad input every other frame when `--faults`.
    Perception {
        #[arg(long)]
        namespace: String,
        /// Frames to send.
        #[arg(long, default_value_t = 30)]
        frames: u64,
        /// Milliseconds between frames.
        #[arg(long, default_value_t = 20)]
        period_ms: u64,
        /// Inject the bad inputs of the fault plan.
        #[arg(long)]
        faults: bool,
    },
    /// Receive prediction sets from shared memory.
    Planner {
        #[arg(long)]
        namespace: String,
        /// Also print `scores <seq> <largest BMI among the targets>` per set.
        #[arg(long)]
        print_scores: bool,
        /// Exit after this long without a set, once the first arrived, milliseconds.
        #[arg(long, default_value_t = 1500)]
        idle_exit_ms: u64,
    },
    /// Receive prediction sets over zenoh.
    Listener {
        #[arg(long)]
        namespace: String,
        /// zenoh endpoint of the server.
        #[arg(long)]
        connect: String,
        /// zenoh mode of the listener's session: peer, or client (behind a router).
        #[arg(long, default_value = "peer")]
        mode: ZenohMode,
        /// Publish this many foreign payloads on the predictions key first (they must be refused).
        #[arg(long, default_value_t = 0)]
        inject_garbage: u32,
        /// Also print `latency <seq> <ns>` per set: its arrival time minus its frame's timestamp.
        #[arg(long)]
        print_latency: bool,
        /// Exit after this long without a set, once the first arrived, milliseconds.
        #[arg(long, default_value_t = 1500)]
        idle_exit_ms: u64,
    },
}

/// Agents 1..=6 on a two-lane road, moving at constant speed.
const AGENTS: u32 = 6;

fn agent(id: u32, seq: u64) -> AgentState {
    let lane = (id % 2) as i32;
    AgentState::new(id, if id.is_multiple_of(3) { AgentKind::Automated } else { AgentKind::Human })
        .with_position(id as f32 * 20.0 + seq as f32 * 0.5, lane as f32 * 3.66)
        .with_velocity(25.0, 0.0)
        .with_lane(lane)
}

fn ids(list: impl IntoIterator<Item = u32>) -> String {
    let mut v: Vec<u32> = list.into_iter().collect();
    v.sort_unstable();
    if v.is_empty() { "-".into() } else { v.iter().map(u32::to_string).collect::<Vec<_>>().join(",") }
}

fn all_but(skip: &[u32]) -> String {
    ids((1..=AGENTS).filter(|id| !skip.contains(id)))
}

fn perception(namespace: &str, frames: u64, period: Duration, faults: bool) -> anyhow::Result<()> {
    let mut publisher = PerceptionPublisher::new(namespace, 1)?;
    let mut previous_ns = 0;
    for seq in 0..frames {
        std::thread::sleep(period);
        let mut frame = publisher.loan()?;
        for id in 1..=AGENTS {
            frame.push(agent(id, seq))?;
        }
        let expect = if !faults {
            format!("answered {}", all_but(&[]))
        } else {
            match seq {
                3 => {
                    frame.agents[1].v_s = f32::NAN;
                    format!("answered {}", all_but(&[2]))
                }
                5 => {
                    frame.agents[2].s = f32::INFINITY;
                    format!("answered {}", all_but(&[3]))
                }
                7 => {
                    frame.push(agent(4, seq))?;
                    format!("answered {}", all_but(&[4]))
                }
                9 => {
                    frame.timestamp_ns = previous_ns - 1_000_000;
                    "refused time-backwards".into()
                }
                11 => {
                    frame.agent_count = AGENT_CAPACITY as u32 + 44;
                    "refused over-capacity".into()
                }
                13 => {
                    frame.select_targets(&[1, 999])?;
                    "answered 1".into()
                }
                15 => {
                    frame.agents[4].kind = 77;
                    format!("answered {}", all_but(&[5]))
                }
                17 => {
                    frame.target_mode = 5;
                    "refused bad-target-mode".into()
                }
                19 => {
                    frame.select_targets(&[2, 2, 3])?;
                    "answered 2,3".into()
                }
                21 => {
                    for a in frame.agents.iter_mut().take(AGENTS as usize) {
                        a.d = f32::NEG_INFINITY;
                    }
                    "answered -".into()
                }
                _ => format!("answered {}", all_but(&[])),
            }
        };
        if !expect.starts_with("refused time") {
            previous_ns = frame.timestamp_ns;
        }
        let sent = frame.send()?;
        println!("frame {sent} {expect}");
    }
    println!("done");
    Ok(())
}

/// Runs `receive` until it has been idle for `idle` after the first set (or 60 s in all).
fn receive_until_idle(idle: Duration, mut receive: impl FnMut() -> anyhow::Result<bool>) -> anyhow::Result<()> {
    let start = Instant::now();
    let mut last = None::<Instant>;
    while start.elapsed() < Duration::from_secs(60) {
        if receive()? {
            last = Some(Instant::now());
        } else if last.is_some_and(|t| t.elapsed() >= idle) {
            break;
        }
    }
    println!("done");
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().role {
        Role::Perception { namespace, frames, period_ms, faults } => {
            perception(&namespace, frames, Duration::from_millis(period_ms), faults)
        }
        Role::Planner { namespace, print_scores, idle_exit_ms } => {
            let planner = PlannerSubscriber::new(&namespace)?;
            println!("ready");
            receive_until_idle(Duration::from_millis(idle_exit_ms), || {
                Ok(match planner.receive_timeout(Duration::from_millis(100))? {
                    Some(set) => {
                        println!("set {} {}", set.header().sequence, ids(set.targets().iter().map(|t| t.agent_id)));
                        if print_scores {
                            let bmi = set.targets().iter().map(|t| t.behaviour.bmi).fold(0.0f32, f32::max);
                            println!("scores {} {bmi}", set.header().sequence);
                        }
                        true
                    }
                    None => false,
                })
            })
        }
        Role::Listener { namespace, connect, mode, inject_garbage, print_latency, idle_exit_ms } => {
            let remote = RemoteSubscriber::new(&namespace, &ZenohEndpoints::connect_to(connect).in_mode(mode))?;
            remote.wait_for_server(Duration::from_secs(20)).context("no server")?;
            if inject_garbage > 0 {
                inject(&remote, &namespace, inject_garbage)?;
            }
            println!("ready");
            receive_until_idle(Duration::from_millis(idle_exit_ms), || {
                Ok(match remote.recv_timeout(Duration::from_millis(100)) {
                    Ok(Some(set)) => {
                        println!("set {} {}", set.header.sequence, ids(set.targets.iter().map(|t| t.agent_id)));
                        if print_latency {
                            let latency = cogtraj_proto::now_ns().saturating_sub(set.header.frame_timestamp_ns);
                            println!("latency {} {latency}", set.header.sequence);
                        }
                        true
                    }
                    Ok(None) => false,
                    Err(ClientError::Decode { source, .. }) => {
                        println!("refused {source}");
                        true
                    }
                    Err(other) => return Err(other.into()),
                })
            })?;
            println!("missed {}", remote.sets_missed());
            Ok(())
        }
    }
}

/// Puts foreign and truncated payloads on the predictions key through the subscriber's own
/// session, which zenoh delivers to that same subscriber.
fn inject(remote: &RemoteSubscriber, namespace: &str, count: u32) -> anyhow::Result<()> {
    use zenoh::Wait;
    let key = cogtraj_proto::names::predictions_service(namespace);
    let genuine = cogtraj_proto::codec::encode_prediction_set(cogtraj_proto::PredictionSet::default().view());
    for k in 0..count {
        let payload: Vec<u8> =
            if k % 2 == 0 { b"not a cogtraj message".to_vec() } else { genuine[..genuine.len() - 3].to_vec() };
        remote.session().put(&key, payload).wait().map_err(|e| anyhow::anyhow!("zenoh put failed: {e}"))?;
    }
    Ok(())
}
