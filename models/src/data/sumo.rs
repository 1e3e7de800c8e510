//! Mixed-autonomy highway traffic generated with Eclipse SUMO.
//!
//! The road is a US-101-like freeway: 5 mainline lanes of 3.66 m at 29 m/s, 400 m of road
//! upstream for warm-up, a 640 m study area in which an on-ramp joins as an auxiliary lane at
//! x = 160 m and leaves as an off-ramp at x = 460 m. Three human driver profiles (Krauss with
//! driver imperfection: cautious, normal, aggressive) and two automated ones (ACC, CACC) share
//! the road, 80 % human and 20 % automated; arrivals are random (one Bernoulli draw per second and
//! flow). `--step-length 0.1 --lanechange.duration 4` makes every lane change a continuous 4 s
//! motion. SUMO 1.28.0 crashes on some seeds: a run that fails is retried with another seed,
//! and the seed that ran is recorded in the recording's name.
//!
//! SUMO is installed from PyPI (`eclipse-sumo==1.28.0`) into a virtual environment of the
//! project when it is missing ([`ensure_sumo`]).

use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use super::fcd::{self, FcdLayout};
use super::{DataError, DriverProfile, Recording};

/// The SUMO release the generator is written and tested against.
pub const SUMO_VERSION: &str = "1.28.0";

/// Lane width, metres.
pub const LANE_WIDTH: f32 = 3.66;
/// Mainline lanes.
pub const LANES: u32 = 5;

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SumoSpec {
    /// Independent runs, each with its own seed.
    pub runs: u32,
    /// Seed of the first run; run `k` uses `first_seed + k`.
    pub first_seed: u64,
    /// Simulated time recorded per run, seconds (after the warm-up).
    pub seconds: f64,
    /// Simulated warm-up per run before recording starts, seconds.
    pub warmup_s: f64,
    /// Mainline demand, vehicles per hour.
    pub mainline_veh_per_hour: f64,
    /// On-ramp demand, vehicles per hour.
    pub ramp_veh_per_hour: f64,
    /// Share of mainline vehicles that take the off-ramp.
    pub exit_share: f64,
    /// Share of automated vehicles (ACC and CACC, half each).
    pub automated_share: f64,
}

impl Default for SumoSpec {
    /// The default dataset: 4 runs of 10 simulated minutes (about 2 minutes of wall time here).
    fn default() -> Self {
        Self {
            runs: 4,
            first_seed: 1,
            seconds: 600.0,
            warmup_s: 60.0,
            mainline_veh_per_hour: 6500.0,
            ramp_veh_per_hour: 900.0,
            exit_share: 0.1,
            automated_share: 0.2,
        }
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

/// Writes the network sources and builds `net.net.xml` in `dir`.
///
/// # Errors
/// [`DataError`] when a file cannot be written or netconvert fails.
pub fn build_network(tools: &SumoTools, dir: &Path) -> Result<PathBuf, DataError> {
    let w = LANE_WIDTH;
    let write = |name: &str, text: String| -> Result<PathBuf, DataError> {
        let path = dir.join(name);
        std::fs::write(&path, text).map_err(DataError::io(&path))?;
        Ok(path)
    };
    let nodes = write(
        "net.nod.xml",
        r#"<nodes>
  <node id="start" x="-400" y="0"/>
  <node id="study" x="0" y="0"/>
  <node id="merge" x="160" y="0"/>
  <node id="diverge" x="460" y="0"/>
  <node id="end" x="640" y="0"/>
  <node id="ramp_in" x="-150" y="-60"/>
  <node id="ramp_out" x="700" y="-60"/>
</nodes>
"#
        .to_owned(),
    )?;
    let edges = write(
        "net.edg.xml",
        format!(
            r#"<edges>
  <edge id="upstream" from="start" to="study" numLanes="5" speed="29" width="{w}"/>
  <edge id="approach" from="study" to="merge" numLanes="5" speed="29" width="{w}"/>
  <edge id="weave" from="merge" to="diverge" numLanes="6" speed="29" width="{w}"/>
  <edge id="downstream" from="diverge" to="end" numLanes="5" speed="29" width="{w}"/>
  <edge id="on_ramp" from="ramp_in" to="merge" numLanes="1" speed="25" width="{w}"/>
  <edge id="off_ramp" from="diverge" to="ramp_out" numLanes="1" speed="25" width="{w}"/>
</edges>
"#
        ),
    )?;
    let mut connections = String::from("<connections>\n");
    for lane in 0..LANES {
        connections +=
            &format!("  <connection from=\"approach\" to=\"weave\" fromLane=\"{lane}\" toLane=\"{}\"/>\n", lane + 1);
        connections +=
            &format!("  <connection from=\"weave\" to=\"downstream\" fromLane=\"{}\" toLane=\"{lane}\"/>\n", lane + 1);
    }
    connections += "  <connection from=\"on_ramp\" to=\"weave\" fromLane=\"0\" toLane=\"0\"/>\n";
    connections += "  <connection from=\"weave\" to=\"off_ramp\" fromLane=\"0\" toLane=\"0\"/>\n</connections>\n";
    let connections = write("net.con.xml", connections)?;
    let net = dir.join("net.net.xml");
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

/// The vehicle types: three human profiles and two automated ones.
fn vehicle_types(spec: &SumoSpec) -> String {
    let human = (1.0 - spec.automated_share).max(0.0);
    let auto = spec.automated_share.max(0.0) / 2.0;
    let ty = |p: DriverProfile, share: f64, attrs: &str| {
        format!(
            "    <vType id=\"{}\" probability=\"{share:.4}\" length=\"4.5\" width=\"1.8\" {attrs}/>\n",
            p.sumo_type()
        )
    };
    let mut out = String::from("  <vTypeDistribution id=\"mix\">\n");
    out += &ty(
        DriverProfile::Cautious,
        human * 0.3,
        r#"carFollowModel="Krauss" tau="1.6" accel="1.8" decel="3.5" minGap="3.0" sigma="0.5" speedFactor="0.92" lcAssertive="0.7""#,
    );
    out += &ty(
        DriverProfile::Normal,
        human * 0.45,
        r#"carFollowModel="Krauss" tau="1.2" accel="2.5" decel="4.5" minGap="2.5" sigma="0.4""#,
    );
    out += &ty(
        DriverProfile::Aggressive,
        human * 0.25,
        r#"carFollowModel="Krauss" tau="0.9" accel="3.2" decel="5.5" minGap="1.8" sigma="0.3" speedFactor="1.10" lcAssertive="2.0" lcSpeedGain="2.5""#,
    );
    out += &ty(
        DriverProfile::Acc,
        auto,
        r#"carFollowModel="ACC" tau="1.2" accel="2.0" decel="4.0" minGap="2.5" sigma="0""#,
    );
    out += &ty(
        DriverProfile::Cacc,
        auto,
        r#"carFollowModel="CACC" tau="0.6" accel="2.0" decel="4.0" minGap="2.0" sigma="0""#,
    );
    out + "  </vTypeDistribution>\n"
}

/// Writes the demand of one run.
fn write_routes(path: &Path, spec: &SumoSpec) -> Result<(), DataError> {
    let end = spec.warmup_s + spec.seconds;
    let per_second = |vph: f64| (vph / 3600.0).clamp(0.0, 1.0);
    let through = spec.mainline_veh_per_hour * (1.0 - spec.exit_share);
    let exiting = spec.mainline_veh_per_hour * spec.exit_share;
    // The mainline is split over its lanes by SUMO ("best" lane); each flow draws once per second,
    // so the mainline demand is split into five flows to stay below one vehicle per second each.
    let mut text = format!("<routes>\n{}", vehicle_types(spec));
    text += "  <route id=\"through\" edges=\"upstream approach weave downstream\"/>\n";
    text += "  <route id=\"exit\" edges=\"upstream approach weave off_ramp\"/>\n";
    text += "  <route id=\"merge\" edges=\"on_ramp weave downstream\"/>\n";
    for lane in 0..LANES {
        text += &format!(
            "  <flow id=\"through{lane}\" type=\"mix\" route=\"through\" begin=\"0\" end=\"{end}\" probability=\"{:.5}\" departLane=\"{lane}\" departSpeed=\"desired\"/>\n",
            per_second(through / f64::from(LANES))
        );
    }
    text += &format!(
        "  <flow id=\"exit\" type=\"mix\" route=\"exit\" begin=\"0\" end=\"{end}\" probability=\"{:.5}\" departLane=\"0\" departSpeed=\"desired\"/>\n",
        per_second(exiting)
    );
    text += &format!(
        "  <flow id=\"merge\" type=\"mix\" route=\"merge\" begin=\"0\" end=\"{end}\" probability=\"{:.5}\" departLane=\"0\" departSpeed=\"desired\"/>\n",
        per_second(spec.ramp_veh_per_hour)
    );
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
) -> Result<(PathBuf, u64), DataError> {
    std::fs::create_dir_all(dir).map_err(DataError::io(dir))?;
    let routes = dir.join("demand.rou.xml");
    write_routes(&routes, spec)?;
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
/// `sumo-seed-<seed>`; `progress` is called after each run.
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
    let net = build_network(&tools, out)?;
    let layout = layout(spec);
    let mut recordings = Vec::new();
    for run in 0..spec.runs {
        let seed = spec.first_seed + u64::from(run);
        let (fcd_path, used) = simulate(&tools, &net, &out.join(format!("run-{run:03}")), seed, spec)?;
        recordings.push(fcd::load(&fcd_path, &format!("sumo-seed-{used}"), &layout)?);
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
        let spec = SumoSpec { runs: 1, ..SumoSpec::default() };
        let (fcd, used) = simulate(&tools, &dir.path().join("net.net.xml"), &dir.path().join("run"), 7, &spec).unwrap();
        assert_eq!(used, 7 + 10_007, "the seed after the crash");
        let rec = fcd::load(&fcd, "x", &layout(&spec)).unwrap();
        assert_eq!(rec.tracks.len(), 1);
        let (_, used) = simulate(&tools, &dir.path().join("net.net.xml"), &dir.path().join("run2"), 8, &spec).unwrap();
        assert_eq!(used, 8, "a good seed runs as asked");
    }
}
