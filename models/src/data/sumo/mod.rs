//! Mixed-autonomy highway traffic generated with Eclipse SUMO.
//!
//! Each run drives one of three US-101-like freeway layouts (`road.rs`: a weaving section between
//! an on- and an off-ramp, a lane drop before a bottleneck, an on-ramp with an acceleration lane)
//! at one demand level, from free flow to stop-and-go, with a population of drivers (`drivers.rs`)
//! whose parameters are drawn per vehicle type from distributions calibrated against NGSIM
//! US-101 (`cogtraj data compare`), 80 % human and 20 % automated (ACC, CACC). Run `k` takes
//! road `k mod roads` and demand level `(k / roads) mod levels`, so 12 runs cover every pair of
//! the default 3 roads and 4 levels. Arrivals are random (one Bernoulli draw per second and flow).
//! `--step-length 0.1 --lanechange.duration 4` makes every lane change a continuous 4 s
//! motion. SUMO 1.28.0 crashes on some seeds: a run that fails is retried with another seed,
//! and the seed that ran is recorded in the recording's name.
//!
//! SUMO keeps vehicles on their lane's centre line; each vehicle gets a smooth lateral wander of
//! its own (`wander.rs`), as real drivers have.
//!
//! [`SumoSpec::free_flow`] is the original generator (one road, one demand, five fixed driver
//! types), kept to compare against.
//!
//! SUMO is installed from PyPI (`eclipse-sumo==1.28.0`) into a virtual environment of the
//! project when it is missing ([`ensure_sumo`]).

mod drivers;
mod road;
mod wander;

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::fcd::{self, FcdLayout};
use super::{DataError, Recording};
pub use drivers::{Drivers, HumanDriver};
pub use road::Road;

/// The SUMO release the generator is written and tested against.
pub const SUMO_VERSION: &str = "1.28.0";

/// Lane width, metres.
pub const LANE_WIDTH: f32 = 3.66;
/// Mainline lanes.
pub const LANES: u32 = 5;

/// What to simulate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SumoSpec {
    /// Independent runs, each with its own seed.
    pub runs: u32,
    /// Seed of the first run; run `k` uses `first_seed + k`.
    pub first_seed: u64,
    /// Simulated time recorded per run, seconds (after the warm-up).
    pub seconds: f64,
    /// Simulated warm-up per run before recording starts, seconds.
    pub warmup_s: f64,
    /// Road layouts; run `k` drives `roads[k mod len]`.
    pub roads: Vec<Road>,
    /// Lanes of the downstream bottleneck 160 m past the study area that makes high demand
    /// congest (`None`: no bottleneck).
    pub bottleneck_lanes: Option<u32>,
    /// Mainline demand levels, vehicles per hour; run `k` uses level `(k / roads) mod len`.
    pub mainline_veh_per_hour: Vec<f64>,
    /// On-ramp demand, vehicles per hour (roads with an on-ramp).
    pub ramp_veh_per_hour: f64,
    /// Share of mainline vehicles that take the off-ramp (roads with one).
    pub exit_share: f64,
    /// Share of automated vehicles (ACC and CACC, half each).
    pub automated_share: f64,
    /// The driver population.
    pub drivers: Drivers,
    /// Largest amplitude of each of the three sinusoids of a vehicle's lateral wander, metres
    /// (`wander`); 0 keeps SUMO's lane centre lines.
    pub lateral_wander_m: f64,
}

impl Default for SumoSpec {
    /// The calibrated dataset: 12 runs of 5 simulated minutes, every road at every demand level,
    /// sampled drivers.
    fn default() -> Self {
        Self {
            runs: 12,
            first_seed: 1,
            seconds: 300.0,
            warmup_s: 240.0,
            roads: Road::ALL.to_vec(),
            bottleneck_lanes: Some(2),
            mainline_veh_per_hour: vec![3000.0, 4000.0, 4500.0, 5500.0],
            ramp_veh_per_hour: 1000.0,
            exit_share: 0.1,
            automated_share: 0.2,
            drivers: Drivers::Sampled { types: 48 },
            lateral_wander_m: 0.15,
        }
    }
}

impl SumoSpec {
    /// The original, uncalibrated generator: 4 runs of 10 simulated minutes of free-flowing
    /// traffic on the weaving road at 6,500 vehicles per hour, five fixed driver types.
    pub fn free_flow() -> Self {
        Self {
            runs: 4,
            seconds: 600.0,
            warmup_s: 60.0,
            roads: vec![Road::Weave],
            bottleneck_lanes: None,
            mainline_veh_per_hour: vec![6500.0],
            ramp_veh_per_hour: 900.0,
            drivers: Drivers::Profiles,
            lateral_wander_m: 0.0,
            ..Self::default()
        }
    }

    /// The road and mainline demand of run `run`.
    pub fn run_setting(&self, run: u32) -> (Road, f64) {
        let roads = self.roads.len().max(1);
        let road = self.roads.get(run as usize % roads).copied().unwrap_or(Road::Weave);
        let levels = self.mainline_veh_per_hour.len().max(1);
        let demand = self.mainline_veh_per_hour.get((run as usize / roads) % levels).copied().unwrap_or(0.0);
        (road, demand)
    }
}

/// Paths of the SUMO programs.
#[derive(Debug, Clone)]
pub struct SumoTools {
    /// The simulator.
    pub sumo: PathBuf,
    /// The network builder.
    pub netconvert: PathBuf,
}

fn tool_error(program: &str, problem: impl Into<String>) -> DataError {
    DataError::Tool { program: program.to_owned(), problem: problem.into() }
}

/// The SUMO programs in the virtual environment `venv`, installing `eclipse-sumo` there first
/// when they are missing.
///
/// # Errors
/// [`DataError::Tool`] when python3, venv or pip fail.
pub fn ensure_sumo(venv: &Path) -> Result<SumoTools, DataError> {
    let bin = venv.join("bin");
    let tools = SumoTools { sumo: bin.join("sumo"), netconvert: bin.join("netconvert") };
    if tools.sumo.exists() && tools.netconvert.exists() {
        return Ok(tools);
    }
    tracing::info!(venv = %venv.display(), "installing eclipse-sumo=={SUMO_VERSION} into a virtual environment");
    run(Command::new("python3").arg("-m").arg("venv").arg(venv), "python3 -m venv")?;
    let pip = bin.join("pip");
    run(
        Command::new(&pip).args([
            "install",
            "--quiet",
            "--disable-pip-version-check",
            &format!("eclipse-sumo=={SUMO_VERSION}"),
        ]),
        "pip install eclipse-sumo",
    )?;
    if !tools.sumo.exists() {
        return Err(tool_error("pip install eclipse-sumo", format!("{} is still missing", tools.sumo.display())));
    }
    Ok(tools)
}

fn run(command: &mut Command, what: &str) -> Result<std::process::Output, DataError> {
    let out = command.output().map_err(|e| tool_error(what, e.to_string()))?;
    if !out.status.success() {
        let stderr = String::from_utf8_lossy(&out.stderr);
        let tail: String =
            stderr.lines().rev().take(5).collect::<Vec<_>>().into_iter().rev().collect::<Vec<_>>().join("\n");
        return Err(tool_error(what, format!("{}: {tail}", out.status)));
    }
    Ok(out)
}

/// The study area's layout in SUMO's coordinates: nodes lie on y = 0 and lanes spread to the
/// right of the edge line, so mainline lane k's centre is at y = -(LANES - k - 0.5) * width.
pub fn layout(spec: &SumoSpec) -> FcdLayout {
    FcdLayout {
        lane0_y: -(LANES as f32 - 0.5) * LANE_WIDTH,
        lane_width: LANE_WIDTH,
        x_range: (0.0, 640.0),
        lanes: (-1, LANES as i32 - 1),
        warmup_s: spec.warmup_s,
        size: (4.5, 1.8),
    }
}

/// Writes the network sources of `road` and builds `net-<road>.net.xml` in `dir`.
///
/// # Errors
/// [`DataError`] when a file cannot be written or netconvert fails.
pub fn build_network(tools: &SumoTools, dir: &Path, road: Road, bottleneck: Option<u32>) -> Result<PathBuf, DataError> {
    let write = |suffix: &str, text: String| -> Result<PathBuf, DataError> {
        let path = dir.join(format!("net-{road}.{suffix}.xml"));
        std::fs::write(&path, text).map_err(DataError::io(&path))?;
        Ok(path)
    };
    let [nodes, edges, connections] = road.plain_xml(bottleneck);
    let nodes = write("nod", nodes)?;
    let edges = write("edg", edges)?;
    let connections = write("con", connections)?;
    let net = dir.join(format!("net-{road}.net.xml"));
    run(
        Command::new(&tools.netconvert)
            .arg("--node-files")
            .arg(&nodes)
            .arg("--edge-files")
            .arg(&edges)
            .arg("--connection-files")
            .arg(&connections)
            .args(["--offset.disable-normalization", "true", "--no-turnarounds", "true", "--no-warnings", "true", "-o"])
            .arg(&net),
        "netconvert",
    )?;
    Ok(net)
}

/// Writes the demand of run `run` (seed `seed`) on `road` at `mainline` vehicles per hour.
fn write_routes(path: &Path, spec: &SumoSpec, road: Road, mainline: f64, seed: u64) -> Result<(), DataError> {
    let end = spec.warmup_s + spec.seconds;
    let per_second = |vph: f64| (vph / 3600.0).clamp(0.0, 1.0);
    let exit_share = if road.has_off_ramp() { spec.exit_share } else { 0.0 };
    let through = mainline * (1.0 - exit_share);
    let mut text = format!("<routes>\n{}", spec.drivers.xml(spec.automated_share, seed));
    for (id, edges) in road.routes(spec.bottleneck_lanes) {
        text += &format!("  <route id=\"{id}\" edges=\"{edges}\"/>\n");
    }
    let flow = |id: &str, route: &str, vph: f64, lane: u32| {
        format!(
            "  <flow id=\"{id}\" type=\"mix\" route=\"{route}\" begin=\"0\" end=\"{end}\" probability=\"{:.5}\" departLane=\"{lane}\" departSpeed=\"desired\"/>\n",
            per_second(vph)
        )
    };
    // Each flow draws once per second, so the mainline demand is split into one flow per lane to
    // stay below one vehicle per second each.
    for lane in 0..LANES {
        text += &flow(&format!("through{lane}"), "through", through / f64::from(LANES), lane);
    }
    if road.has_off_ramp() {
        text += &flow("exit", "exit", mainline * exit_share, 0);
    }
    if road.has_on_ramp() {
        text += &flow("merge", "merge", spec.ramp_veh_per_hour, 0);
    }
    text += "</routes>\n";
    std::fs::write(path, text).map_err(DataError::io(path))
}

/// Tries at most this many seeds for one run.
const ATTEMPTS: u64 = 4;

/// Runs SUMO once in `dir` (routes written there) and returns the FCD file and the seed that ran.
///
/// # Errors
/// [`DataError::Tool`] when every attempt crashed.
pub fn simulate(
    tools: &SumoTools,
    net: &Path,
    dir: &Path,
    seed: u64,
    spec: &SumoSpec,
    (road, mainline): (Road, f64),
) -> Result<(PathBuf, u64), DataError> {
    std::fs::create_dir_all(dir).map_err(DataError::io(dir))?;
    let routes = dir.join("demand.rou.xml");
    write_routes(&routes, spec, road, mainline, seed)?;
    let fcd = dir.join("fcd.csv");
    let mut last_error = None;
    for attempt in 0..ATTEMPTS {
        let seed = seed + attempt * 10_007;
        let result = run(
            Command::new(&tools.sumo)
                .arg("-n")
                .arg(net)
                .arg("-r")
                .arg(&routes)
                .args(["--step-length", "0.1", "--lanechange.duration", "4", "--seed", &seed.to_string()])
                .args(["--begin", "0", "--end", &format!("{}", spec.warmup_s + spec.seconds)])
                .arg("--fcd-output")
                .arg(&fcd)
                .args([
                    "--fcd-output.acceleration",
                    "true",
                    "--fcd-output.attributes",
                    "id,type,x,y,angle,speed,acceleration,lane,pos,posLat",
                ])
                .args(["--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true"]),
            "sumo",
        );
        match result {
            Ok(_) => return Ok((fcd, seed)),
            Err(e) => {
                tracing::warn!(seed, error = %e, "SUMO run failed, retrying with another seed");
                last_error = Some(e);
            }
        }
    }
    Err(last_error.unwrap_or_else(|| tool_error("sumo", "no attempt was made")))
}

/// Generates every run of `spec` under `out` and reads them back as recordings named
/// `sumo-<road>-<demand>-seed-<seed>`; `progress` is called after each run.
///
/// # Errors
/// [`DataError`] when SUMO cannot be installed or run, or its output is unreadable.
pub fn generate(
    spec: &SumoSpec,
    out: &Path,
    venv: &Path,
    mut progress: impl FnMut(u32),
) -> Result<Vec<Recording>, DataError> {
    let tools = ensure_sumo(venv)?;
    std::fs::create_dir_all(out).map_err(DataError::io(out))?;
    let mut networks = std::collections::HashMap::new();
    for &road in &spec.roads {
        networks.insert(road, build_network(&tools, out, road, spec.bottleneck_lanes)?);
    }
    let layout = layout(spec);
    let mut recordings = Vec::new();
    for run in 0..spec.runs {
        let seed = spec.first_seed + u64::from(run);
        let (road, demand) = spec.run_setting(run);
        let net = match networks.get(&road) {
            Some(net) => net.clone(),
            None => build_network(&tools, out, road, spec.bottleneck_lanes)?,
        };
        let (fcd_path, used) = simulate(&tools, &net, &out.join(format!("run-{run:03}")), seed, spec, (road, demand))?;
        let mut recording = fcd::load(&fcd_path, &format!("sumo-{road}-{demand:.0}-seed-{used}"), &layout)?;
        wander::add(&mut recording, spec.lateral_wander_m, used);
        recordings.push(recording);
        progress(run + 1);
    }
    Ok(recordings)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    /// A stand-in for `sumo` that crashes on seed 7 (like SUMO 1.28.0 on some seeds) and
    /// otherwise writes an FCD file with one vehicle.
    fn fake_sumo(dir: &Path) -> SumoTools {
        let script = dir.join("sumo");
        std::fs::write(
            &script,
            "#!/bin/sh\nout=''\nwhile [ $# -gt 0 ]; do\n  case \"$1\" in\n    --seed) [ \"$2\" = 7 ] && kill -SEGV $$ ;;\n    --fcd-output) out=\"$2\" ;;\n  esac\n  shift\ndone\nprintf 'timestep_time;vehicle_id;vehicle_x;vehicle_y;vehicle_angle;vehicle_type;vehicle_speed;vehicle_acceleration\\n70.0;a;10;-16.47;90;normal;20;0\\n' > \"$out\"\n",
        )
        .unwrap();
        std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
        SumoTools { sumo: script, netconvert: dir.join("netconvert") }
    }

    #[test]
    fn a_crashing_seed_is_retried_with_another() {
        let dir = tempfile::tempdir().unwrap();
        let tools = fake_sumo(dir.path());
        // The fake's one row is at 70 s: after this warm-up.
        let spec = SumoSpec { runs: 1, warmup_s: 60.0, ..SumoSpec::default() };
        let setting = spec.run_setting(0);
        let (fcd, used) =
            simulate(&tools, &dir.path().join("net.net.xml"), &dir.path().join("run"), 7, &spec, setting).unwrap();
        assert_eq!(used, 7 + 10_007, "the seed after the crash");
        let rec = fcd::load(&fcd, "x", &layout(&spec)).unwrap();
        assert_eq!(rec.tracks.len(), 1);
        let (_, used) =
            simulate(&tools, &dir.path().join("net.net.xml"), &dir.path().join("run2"), 8, &spec, setting).unwrap();
        assert_eq!(used, 8, "a good seed runs as asked");
    }

    #[test]
    fn runs_cover_every_road_at_every_demand_level() {
        let spec = SumoSpec::default();
        let settings: std::collections::BTreeSet<(String, u64)> =
            (0..spec.runs).map(|k| spec.run_setting(k)).map(|(r, d)| (r.to_string(), d as u64)).collect();
        assert_eq!(settings.len(), spec.roads.len() * spec.mainline_veh_per_hour.len());
        assert_eq!(SumoSpec::free_flow().run_setting(3), (Road::Weave, 6500.0));
    }

    #[test]
    fn routes_carry_the_demand_of_their_road() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.rou.xml");
        let spec = SumoSpec::default();
        write_routes(&path, &spec, Road::LaneDrop, 7200.0, 1).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(!text.contains("id=\"merge\"") && !text.contains("id=\"exit\""), "no ramps on the lane drop");
        assert_eq!(text.matches("probability=\"0.40000\"").count(), 5, "7,200 veh/h over 5 lanes: 0.4 a second");
        write_routes(&path, &spec, Road::Weave, 7200.0, 1).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("flow id=\"exit\"") && text.contains("flow id=\"merge\""));
    }
}
