//! SUMO floating-car data (FCD) CSV, as written by `sumo --fcd-output FILE.csv`.
//!
//! Semicolon-separated, one row per vehicle per step, columns `timestep_time`, `vehicle_id`,
//! `vehicle_x`, `vehicle_y`, `vehicle_angle` (navigational degrees: 90 is +x), `vehicle_type`,
//! `vehicle_speed`, `vehicle_acceleration`. The road of the generated network runs along +x, so
//! `s = x`; `d = y - layout.lane0_y` and the lane is `round(d / lane_width)`, so lane 0 is the
//! rightmost mainline lane and an auxiliary lane to its right is lane -1. Only rows inside the
//! layout's study area are kept. The vehicle type names the driver profile.

use std::collections::HashMap;
use std::path::Path;

use cogtraj_proto::AgentKind;

use super::assemble::{CsvTable, TrackAssembler, TrackMeta};
use super::{DataError, DriverProfile, Recording, Source, State, TrackPoint, finite_differences};

/// Where the road is in SUMO's coordinates, and which part of it is recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FcdLayout {
    /// `y` of the centre of mainline lane 0 (the rightmost), metres.
    pub lane0_y: f32,
    /// Lane width, metres.
    pub lane_width: f32,
    /// Study area along the road, metres of `x`.
    pub x_range: (f32, f32),
    /// Lanes kept (inclusive): rows further out (ramps) are dropped.
    pub lanes: (i32, i32),
    /// Rows before this time are warm-up and dropped, seconds.
    pub warmup_s: f64,
    /// Vehicle length and width by type, metres (SUMO's FCD does not carry them).
    pub size: (f32, f32),
}

/// Reads a SUMO FCD CSV into a recording called `name`.
///
/// # Errors
/// [`DataError`] naming the file, line and problem.
pub fn load(path: &Path, name: &str, layout: &FcdLayout) -> Result<Recording, DataError> {
    let table = CsvTable::open(path, b';')?;
    let [time, id, x, y, angle, vtype, speed, accel] = table.require([
        "timestep_time",
        "vehicle_id",
        "vehicle_x",
        "vehicle_y",
        "vehicle_angle",
        "vehicle_type",
        "vehicle_speed",
        "vehicle_acceleration",
    ])?;
    let mut ids: HashMap<String, u32> = HashMap::new();
    let mut tracks = TrackAssembler::new(path);
    let mut step_s = None::<f64>;
    let mut last_t = f64::NEG_INFINITY;
    table.for_each_row(|line, row| {
        let t: f64 = row.number(line, time, "timestep_time")?;
        if t < last_t {
            return Err(DataError::malformed(path, line, format!("time {t} s after {last_t} s")));
        }
        if t > last_t && last_t.is_finite() {
            step_s.get_or_insert(t - last_t);
        }
        last_t = t;
        // A step without any vehicle is written as one row with empty vehicle fields.
        if row.text(line, id)?.is_empty() {
            return Ok(());
        }
        let xv: f32 = row.number(line, x, "vehicle_x")?;
        let dv = row.number::<f32>(line, y, "vehicle_y")? - layout.lane0_y;
        let lane = (dv / layout.lane_width).round() as i32;
        if t < layout.warmup_s
            || xv < layout.x_range.0
            || xv > layout.x_range.1
            || lane < layout.lanes.0
            || lane > layout.lanes.1
        {
            return Ok(());
        }
        let type_name = row.text(line, vtype)?;
        let profile = DriverProfile::from_sumo_type(type_name);
        let next = ids.len() as u32;
        let vid = *ids.entry(row.text(line, id)?.to_owned()).or_insert(next);
        let heading = row.number::<f32>(line, angle, "vehicle_angle")?.to_radians();
        let v: f32 = row.number(line, speed, "vehicle_speed")?;
        let meta = TrackMeta {
            kind: profile.map_or(AgentKind::Unknown, DriverProfile::kind),
            profile,
            length: layout.size.0,
            width: layout.size.1,
        };
        let point = TrackPoint {
            t,
            state: State {
                s: xv,
                d: dv,
                v_s: v * heading.sin(),
                v_d: v * heading.cos(),
                a_s: row.number(line, accel, "vehicle_acceleration")?,
                a_d: 0.0,
                lane,
            },
        };
        tracks.push(line, vid, meta, point)
    })?;
    for points in tracks.points_mut() {
        let t: Vec<f64> = points.iter().map(|p| p.t).collect();
        let v_d: Vec<f32> = points.iter().map(|p| p.state.v_d).collect();
        for (p, a) in points.iter_mut().zip(finite_differences(&t, &v_d)) {
            p.state.a_d = a;
        }
    }
    let rate = step_s.filter(|s| *s > 0.0).map_or(10.0, |s| 1.0 / s);
    Ok(Recording { name: name.to_owned(), source: Source::Sumo, sample_rate_hz: rate, tracks: tracks.finish()? })
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "timestep_time;vehicle_id;vehicle_x;vehicle_y;vehicle_angle;vehicle_type;vehicle_speed;vehicle_pos;vehicle_lane;vehicle_acceleration;vehicle_accelerationLat;vehicle_posLat";

    fn layout() -> FcdLayout {
        FcdLayout {
            lane0_y: -16.47,
            lane_width: 3.66,
            x_range: (0.0, 640.0),
            lanes: (-1, 4),
            warmup_s: 0.0,
            size: (4.5, 1.8),
        }
    }

    /// Heading 90 degrees is straight along +x: v_s = speed, v_d = 0; y = -12.81 is one lane
    /// left of lane 0 (d = 3.66).
    #[test]
    fn rows_become_road_coordinates_with_profiles() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fcd.csv");
        let body = "0.00;;;;;;;;;;;\n0.00;h.0;10.0;-12.81;90.00;aggressive;25.0;10;s1_1;0.5;0;0\n0.10;h.0;12.5;-12.81;90.00;aggressive;25.0;12.5;s1_1;0.5;0;0\n0.10;ramp.0;700.0;-40.0;80.00;acc;20.0;0;on_0;0;0;0\n";
        std::fs::write(&path, format!("{HEADER}\n{body}")).unwrap();
        let rec = load(&path, "seed-1", &layout()).unwrap();
        assert_eq!(rec.tracks.len(), 1, "the ramp vehicle is outside the study area");
        let t = &rec.tracks[0];
        assert_eq!(t.profile, Some(DriverProfile::Aggressive));
        assert_eq!(t.kind, AgentKind::Human);
        let p = t.points[1].state;
        assert!((p.v_s - 25.0).abs() < 1e-4 && p.v_d.abs() < 1e-4);
        assert!((p.d - 3.66).abs() < 1e-4 && p.lane == 1);
        assert!((rec.sample_rate_hz - 10.0).abs() < 1e-9);
    }

    #[test]
    fn time_going_back_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("fcd.csv");
        let body = "0.20;a;10;-16.47;90;normal;20;0;x;0;0;0\n0.10;a;12;-16.47;90;normal;20;0;x;0;0;0\n";
        std::fs::write(&path, format!("{HEADER}\n{body}")).unwrap();
        let err = load(&path, "x", &layout()).unwrap_err().to_string();
        assert!(err.contains("fcd.csv:3") && err.contains("after"), "{err}");
    }
}
