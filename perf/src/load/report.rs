//! The harness's output: one JSON file with every figure and the exact configuration of every
//! run, a markdown report, and PNG plots (percentiles against load, latency over time, the
//! stage breakdown, the HdrHistogram percentile distribution).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context;
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::run::RunResult;
use super::search::{Capacity, Sweep};
use super::{StageSummary, steal_percent};

/// Two runs that differ in one setting, measured one after the other.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Comparison {
    /// What differs, e.g. "WaitSet against busy-poll".
    pub name: String,
    /// The first setting's label and run.
    pub a: (String, RunResult),
    /// The second setting's label and run.
    pub b: (String, RunResult),
}

/// Everything one invocation of the harness measured.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Report {
    /// The command line that made it.
    pub command: String,
    /// The CPU model and the cores the machine has.
    pub machine: String,
    /// Seconds since the UNIX epoch at the start.
    pub started_unix_s: u64,
    /// Single runs.
    pub runs: Vec<RunResult>,
    /// Sweeps.
    pub sweeps: Vec<Sweep>,
    /// The capacity search, if one ran.
    pub capacity: Option<Capacity>,
    /// Comparisons.
    pub comparisons: Vec<Comparison>,
}

/// What this machine is, for the report's header.
pub fn machine() -> String {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines().find(|l| l.starts_with("model name")).map(|l| l.split(':').nth(1).unwrap_or("").trim().to_owned())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{cpu}, {cores} cores available")
}

impl Report {
    /// Every run of the report, in order, with a label.
    pub fn all_runs(&self) -> Vec<(String, &RunResult)> {
        let mut out: Vec<(String, &RunResult)> = self.runs.iter().map(|r| (describe(r), r)).collect();
        for s in &self.sweeps {
            out.extend(s.runs.iter().zip(&s.values).map(|(r, v)| (format!("{} = {v}", s.dimension.label()), r)));
        }
        if let Some(c) = &self.capacity {
            out.extend(c.probes.iter().map(|(hz, r)| (format!("capacity probe {hz} Hz"), r)));
        }
        for c in &self.comparisons {
            out.push((format!("{}: {}", c.name, c.a.0), &c.a.1));
            out.push((format!("{}: {}", c.name, c.b.0), &c.b.1));
        }
        out
    }

    /// Whether every run's books balance: answered + lost = sent on every path.
    pub fn consistent(&self) -> bool {
        self.all_runs().iter().all(|(_, r)| r.paths.iter().all(|p| p.answered + p.lost == r.sent))
    }

    /// Writes `report.json`, `report.md` and the PNG plots into `dir`; returns the files.
    ///
    /// # Errors
    /// When a file cannot be written or a plot cannot be drawn.
    pub fn write(&self, dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut files = Vec::new();
        let json = dir.join("report.json");
        std::fs::write(&json, serde_json::to_vec_pretty(self)?)
            .with_context(|| format!("writing {}", json.display()))?;
        files.push(json);
        cogtraj_models::plot::register_font()?;
        let mut plots = Vec::new();
        for s in &self.sweeps {
            let path = dir.join(format!("sweep-{}.png", format!("{:?}", s.dimension).to_lowercase()));
            plot_sweep(s, &path)?;
            plots.push(path);
        }
        if let Some((label, run)) = self.all_runs().into_iter().find(|(_, r)| r.valid && !r.trace.is_empty()) {
            let path = dir.join("trace.png");
            plot_trace(&label, run, &path)?;
            plots.push(path);
        }
        let valid: Vec<(String, &RunResult)> = self.all_runs().into_iter().filter(|(_, r)| r.valid).collect();
        let chosen: Vec<(String, &RunResult)> = if self.comparisons.is_empty() {
            valid.into_iter().take(8).collect()
        } else {
            valid.into_iter().filter(|(l, _)| self.comparisons.iter().any(|c| l.starts_with(&c.name))).collect()
        };
        if !chosen.is_empty() {
            let path = dir.join("stages.png");
            plot_stages(&chosen, &path)?;
            plots.push(path.clone());
            let path = dir.join("distribution.png");
            plot_distribution(&chosen, &path)?;
            plots.push(path);
        }
        let md = dir.join("report.md");
        let names: Vec<String> =
            plots.iter().filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned())).collect();
        std::fs::write(&md, self.markdown(&names)).with_context(|| format!("writing {}", md.display()))?;
        files.push(md);
        files.extend(plots);
        Ok(files)
    }

    /// The markdown report; `plots` are the PNG file names beside it.
    pub fn markdown(&self, plots: &[String]) -> String {
        let mut m = String::new();
        let _ = writeln!(m, "# cogtraj load test\n");
        let _ = writeln!(m, "`{}`\n\nMachine: {}.\n", self.command, self.machine);
        let _ = writeln!(
            m,
            "Latency runs from each frame's intended send time (a fixed schedule) to the prediction set's arrival, \
             so stalls are not hidden (coordinated omission corrected); microseconds. Lost = sent - answered, per \
             path. A run in which the harness could not keep its schedule is marked and its latency not used.\n"
        );
        if !self.runs.is_empty() {
            let _ = writeln!(m, "## Runs\n");
            for r in &self.runs {
                run_section(&mut m, &describe(r), r);
            }
        }
        for s in &self.sweeps {
            let _ = writeln!(m, "## Sweep over {}\n", s.dimension.label());
            let _ = writeln!(
                m,
                "| {} | valid | sent | lost (shm / worst zenoh) | shm p50 | shm p99 | shm p99.9 | zenoh p99 | \
                 features p99 | inference p99 | server cores | harness cores | host steal |",
                s.dimension.label()
            );
            let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|---|---|---|");
            for (v, r) in s.values.iter().zip(&s.runs) {
                let _ = writeln!(m, "| {v} | {} |", sweep_cells(r));
            }
            let _ = writeln!(m);
        }
        if let Some(c) = &self.capacity {
            let _ = writeln!(
                m,
                "## Capacity\n\nHighest frame rate with p99 at the planner within {} ms and at most {:.2} % of frames \
                 lost on any path ({} agents, {} targets, {} stream(s)): **{}** (lowest failing rate: {}).\n",
                c.goal.p99_budget_ms,
                c.goal.max_loss * 100.0,
                c.probes.first().map_or(0, |p| p.1.config.agents),
                c.probes.first().map_or(0, |p| p.1.config.targets),
                c.probes.first().map_or(0, |p| p.1.config.streams),
                c.sustainable_hz.map_or("none of the probed rates".to_string(), |hz| format!("{hz} frames/s")),
                c.failed_hz.map_or("none probed".to_string(), |hz| format!("{hz} frames/s")),
            );
            let _ = writeln!(
                m,
                "| frames/s | met | valid | sent | lost (shm / worst zenoh) | shm p50 | shm p99 | shm p99.9 | zenoh p99 | features p99 | inference p99 | server cores | harness cores | host steal |"
            );
            let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
            for (hz, r) in &c.probes {
                let _ = writeln!(m, "| {hz} | {} | {} |", if c.goal.met_by(r) { "yes" } else { "no" }, sweep_cells(r));
            }
            let _ = writeln!(m);
        }
        if !self.comparisons.is_empty() {
            let _ = writeln!(m, "## Comparisons (each pair measured one after the other)\n");
            let _ = writeln!(
                m,
                "| comparison | setting | valid | sent | lost (shm / worst zenoh) | shm p50 | shm p99 | shm p99.9 | zenoh p99 | features p99 | inference p99 | server cores | harness cores | host steal |"
            );
            let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
            for c in &self.comparisons {
                for (label, r) in [&c.a, &c.b] {
                    let _ = writeln!(m, "| {} | {label} | {} |", c.name, sweep_cells(r));
                }
            }
            let _ = writeln!(m);
        }
        if !plots.is_empty() {
            let _ = writeln!(m, "## Plots\n");
            for p in plots {
                let _ = writeln!(m, "![{p}]({p})\n");
            }
        }
        m
    }
}

/// A one-line description of a run's configuration.
pub fn describe(r: &RunResult) -> String {
    let c = &r.config;
    let source = match &c.source {
        super::traffic::TrafficSource::Synthetic => "synthetic highway".to_string(),
        super::traffic::TrafficSource::Recorded(p) => p.display().to_string(),
    };
    format!(
        "{} agents ({} targets), {} frames/s x {} stream(s){}, {} zenoh subscriber(s), {} s, {} {}{}{}, {}, {source}",
        c.agents,
        if c.targets == 0 { "all".to_string() } else { c.targets.to_string() },
        c.rate_hz,
        c.streams,
        if c.burst { " in bursts" } else { "" },
        c.subscribers,
        c.seconds,
        c.model,
        if c.model == "cognitive" { c.precision.as_str() } else { "" },
        if c.model == "cognitive" && !c.weights.is_empty() { format!(" ({})", c.weights) } else { String::new() },
        if c.features || c.model == "cognitive" { ", features on" } else { ", features off" },
        c.wait,
    )
}

/// The host's steal as the report's run section says it.
fn steal(share: Option<f64>) -> String {
    match share {
        Some(_) => format!("the host stole {} of the time the CPUs wanted (hypervisor steal)", steal_percent(share)),
        None => "the kernel does not report what the host stole".into(),
    }
}

fn us(v: f64) -> String {
    format!("{v:.0}")
}

fn sweep_cells(r: &RunResult) -> String {
    let shm = r.planner();
    let worst_zenoh = r.paths.iter().skip(1).map(|p| p.lost).max();
    let zenoh_p99 = r.paths.iter().skip(1).map(|p| p.latency.p99_us).fold(f64::NAN, f64::max);
    let stage = |name: &str| r.stages.iter().find(|s| s.stage == name).map_or(f64::NAN, |s| s.p99_us);
    let latency = |v: f64| if r.valid { us(v) } else { "-".into() };
    format!(
        "{} | {} | {} / {} | {} | {} | {} | {} | {} | {} | {:.2} | {:.2} | {}",
        if r.valid { "yes" } else { "**no**" },
        r.sent,
        shm.lost,
        worst_zenoh.map_or("-".into(), |l| l.to_string()),
        latency(shm.latency.p50_us),
        latency(shm.latency.p99_us),
        latency(shm.latency.p999_us),
        if zenoh_p99.is_nan() { "-".into() } else { latency(zenoh_p99) },
        latency(stage("features")),
        latency(stage("inference")),
        r.server_cores,
        r.harness_cores,
        steal_percent(r.host_steal),
    )
}

fn run_section(m: &mut String, label: &str, r: &RunResult) {
    let _ = writeln!(m, "### {label}\n");
    if let Some(reason) = &r.invalid_reason {
        let _ = writeln!(m, "**Not reported:** {reason}\n");
    }
    let _ = writeln!(
        m,
        "Sent {} measured frames ({} could not be handed to shared memory); the harness sent them {} us late at p99 \
         ({:.2} % beyond the threshold) and used {:.2} of a core, the server {:.2}; {}.\n",
        r.sent,
        r.send_failures,
        us(r.send_lateness.p99_us),
        r.late_send_share * 100.0,
        r.harness_cores,
        r.server_cores,
        steal(r.host_steal)
    );
    let _ =
        writeln!(m, "| path | answered | lost | late | out of order | duplicates | p50 | p90 | p99 | p99.9 | max |");
    let _ = writeln!(m, "|---|---|---|---|---|---|---|---|---|---|---|");
    for p in &r.paths {
        let l = &p.latency;
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            p.path,
            p.answered,
            p.lost,
            p.late,
            p.out_of_order,
            p.duplicates,
            us(l.p50_us),
            us(l.p90_us),
            us(l.p99_us),
            us(l.p999_us),
            us(l.max_us)
        );
    }
    let _ = writeln!(
        m,
        "\n| stage (from the planner's set headers) | p50 | p90 | p99 | p99.9 | max |\n|---|---|---|---|---|---|"
    );
    for s in &r.stages {
        let _ = writeln!(
            m,
            "| {} | {} | {} | {} | {} | {} |",
            s.stage,
            us(s.p50_us),
            us(s.p90_us),
            us(s.p99_us),
            us(s.p999_us),
            us(s.max_us)
        );
    }
    if let Some(server) = &r.server {
        let c = &server.counters;
        let _ = writeln!(
            m,
            "\nServer ({}): received {}, missed {}, answered {}, publish failures {}, targets by constant velocity {}.\n",
            server.model, c.frames_received, c.frames_missed, c.frames_answered, c.publish_failures, c.targets_fallback
        );
        let _ = writeln!(
            m,
            "| server stage (its metrics queryable: this run's fresh server, warm-up included) | count | p50 | p90 | p99 | p99.9 | max |\n|---|---|---|---|---|---|---|"
        );
        for s in &server.stages {
            let _ = writeln!(
                m,
                "| {} | {} | {} | {} | {} | {} | {} |",
                s.stage,
                s.count,
                us(s.p50_us),
                us(s.p90_us),
                us(s.p99_us),
                us(s.p999_us),
                us(s.max_us)
            );
        }
        let _ = writeln!(m);
    }
}

fn draw_err(path: &Path) -> impl Fn(String) -> anyhow::Error + '_ {
    move |e| anyhow::anyhow!("drawing {}: {e}", path.display())
}

fn plot_sweep(s: &Sweep, path: &Path) -> anyhow::Result<()> {
    let err = draw_err(path);
    let root = BitMapBackend::new(path, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let valid: Vec<(f64, &RunResult)> = s.values.iter().copied().zip(&s.runs).filter(|(_, r)| r.valid).collect();
    let y_max =
        valid.iter().map(|(_, r)| r.paths.iter().map(|p| p.latency.p999_us).fold(0.0, f64::max)).fold(1.0, f64::max)
            / 1e3;
    let (x_min, x_max) = s.values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| (a.min(v), b.max(v)));
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("latency against {}", s.dimension.label()), ("sans-serif", 24))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(x_min..x_max.max(x_min + 1.0), 0.0..y_max * 1.1)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc(s.dimension.label())
        .y_desc("latency, ms (intended send to arrival)")
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    type Series = (&'static str, RGBColor, fn(&RunResult) -> f64);
    let series: [Series; 4] = [
        ("shared memory p50", BLUE, |r| r.planner().latency.p50_us),
        ("shared memory p99", RED, |r| r.planner().latency.p99_us),
        ("shared memory p99.9", MAGENTA, |r| r.planner().latency.p999_us),
        ("zenoh p99 (worst subscriber)", GREEN, |r| {
            r.paths.iter().skip(1).map(|p| p.latency.p99_us).fold(f64::NAN, f64::max)
        }),
    ];
    for (name, color, value) in series {
        let points: Vec<(f64, f64)> =
            valid.iter().map(|(x, r)| (*x, value(r) / 1e3)).filter(|p| p.1.is_finite()).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(points.clone(), color.stroke_width(2))))
            .map_err(|e| err(e.to_string()))?
            .label(name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
        chart
            .draw_series(points.into_iter().map(|p| Circle::new(p, 4, color.filled())))
            .map_err(|e| err(e.to_string()))?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

fn plot_trace(label: &str, r: &RunResult, path: &Path) -> anyhow::Result<()> {
    let err = draw_err(path);
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let t_max = r.trace.iter().map(|p| p.0).fold(1.0f32, f32::max);
    let y_max = r.trace.iter().map(|p| p.1 / 1e3).fold(0.1f32, f32::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("latency over time at the planner: {label}"), ("sans-serif", 13))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(0f32..t_max, 0f32..y_max * 1.1)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("seconds into the measurement (frame's intended send time)")
        .y_desc("latency, ms")
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    chart
        .draw_series(r.trace.iter().map(|&(t, l)| Circle::new((t, l / 1e3), 2, BLUE.filled())))
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

fn plot_stages(runs: &[(String, &RunResult)], path: &Path) -> anyhow::Result<()> {
    let err = draw_err(path);
    let height = 200 + 40 * runs.len() as u32;
    let root = BitMapBackend::new(path, (1300, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let median =
        |r: &RunResult, name: &str| r.stages.iter().find(|s| s.stage == name).map_or(0.0, |s: &StageSummary| s.p50_us);
    let names = ["receive", "features", "inference", "queueing, publish and delivery"];
    let colors = [CYAN, BLUE, RED, GREEN];
    let x_max = runs.iter().map(|(_, r)| names.iter().map(|n| median(r, n)).sum::<f64>()).fold(1.0, f64::max) / 1e3;
    let mut chart = ChartBuilder::on(&root)
        .caption("median time per stage, ms (from the planner's set headers)", ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(520)
        .build_cartesian_2d(0.0..x_max * 1.45, (0..runs.len()).into_segmented())
        .map_err(|e| err(e.to_string()))?;
    let labels: Vec<String> = runs.iter().map(|(l, _)| l.clone()).collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_label_formatter(&|v| match v {
            SegmentValue::CenterOf(k) => labels.get(*k).cloned().unwrap_or_default(),
            _ => String::new(),
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (k, (_, r)) in runs.iter().enumerate() {
        let mut x = 0.0;
        for (n, color) in names.iter().zip(colors) {
            let w = median(r, n) / 1e3;
            let bar = Rectangle::new(
                [(x, SegmentValue::Exact(k)), (x + w, SegmentValue::Exact(k + 1))],
                color.mix(0.7).filled(),
            );
            chart.draw_series(std::iter::once(bar)).map_err(|e| err(e.to_string()))?;
            x += w;
        }
    }
    for (n, color) in names.iter().zip(colors) {
        chart
            .draw_series(std::iter::empty::<Circle<(f64, SegmentValue<usize>), u32>>())
            .map_err(|e| err(e.to_string()))?
            .label(*n)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], color.mix(0.7).filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}

/// Latency against percentile on HdrHistogram's "number of nines" axis: x = -log10(1 - p).
fn plot_distribution(runs: &[(String, &RunResult)], path: &Path) -> anyhow::Result<()> {
    let err = draw_err(path);
    let root = BitMapBackend::new(path, (1100, 650)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let nines = |p: f64| -(1.0 - (p / 100.0).min(0.9999)).log10();
    let y_max = runs.iter().flat_map(|(_, r)| r.distribution.iter().map(|d| d.1)).fold(1.0, f64::max) / 1e3;
    let mut chart = ChartBuilder::on(&root)
        .caption("latency by percentile at the planner (HdrHistogram)", ("sans-serif", 20))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(65)
        .build_cartesian_2d(0.0..4.0, 0.0..y_max * 1.1)
        .map_err(|e| err(e.to_string()))?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency, ms")
        .x_label_formatter(&|x| format!("{}", ((1.0 - 10f64.powf(-x)) * 1e4).round() / 100.0))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| err(e.to_string()))?;
    for (k, (label, r)) in runs.iter().enumerate() {
        let color = Palette99::pick(k).to_rgba();
        let points: Vec<(f64, f64)> = r.distribution.iter().map(|&(p, v)| (nines(p), v / 1e3)).collect();
        chart
            .draw_series(std::iter::once(PathElement::new(points, color.stroke_width(2))))
            .map_err(|e| err(e.to_string()))?
            .label(label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], color.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font(("sans-serif", 12))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
}
