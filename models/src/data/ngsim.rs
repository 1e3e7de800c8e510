//! NGSIM trajectory CSV (US-101, I-80, ...), as published by the US DOT.
//!
//! Columns used: `Vehicle_ID`, `Frame_ID` (0.1 s), `Local_X` (lateral, ft, from the left edge),
//! `Local_Y` (longitudinal, ft, front of the vehicle), `v_Length`, `v_Width` (ft), `v_Vel` (ft/s),
//! `v_Acc` (ft/s^2), `Lane_ID` (1 = leftmost). Converted to metres; the reference point moves from
//! the front bumper to the box centre (`s = Local_Y - length / 2`); `d = -Local_X` so that left is
//! positive; lanes become `-Lane_ID` so they grow to the left. NGSIM gives no lateral velocity or
//! acceleration: they are central differences of `d`. Every vehicle is human-driven (2005 data).

use std::path::Path;

use cogtraj_proto::AgentKind;

use super::assemble::{CsvTable, TrackAssembler, TrackMeta};
use super::{DataError, Recording, Source, State, TrackPoint, finite_differences};

/// Metres per foot.
pub const FOOT_M: f32 = 0.3048;

/// Seconds per NGSIM frame.
pub const FRAME_S: f64 = 0.1;

/// Reads one NGSIM trajectory CSV into one recording named after the file.
///
/// # Errors
/// [`DataError`] naming the file, line and problem for a missing column, a non-number, a
/// duplicated or out-of-order frame, or an empty file.
pub fn load(path: &Path) -> Result<Recording, DataError> {
    let table = CsvTable::open(path, b',')?;
    let [id, frame, x, y, length, width, vel, acc, lane] = table.require([
        "Vehicle_ID",
        "Frame_ID",
        "Local_X",
        "Local_Y",
        "v_Length",
        "v_Width",
        "v_Vel",
        "v_Acc",
        "Lane_ID",
    ])?;
    let mut tracks = TrackAssembler::new(path);
    table.for_each_row(|line, row| {
        let length_m = row.number::<f32>(line, length, "v_Length")? * FOOT_M;
        let meta = TrackMeta {
            kind: AgentKind::Human,
            profile: None,
            length: length_m,
            width: row.number::<f32>(line, width, "v_Width")? * FOOT_M,
        };
        let point = TrackPoint {
            t: row.number::<u64>(line, frame, "Frame_ID")? as f64 * FRAME_S,
            state: State {
                s: row.number::<f32>(line, y, "Local_Y")? * FOOT_M - length_m / 2.0,
                d: -row.number::<f32>(line, x, "Local_X")? * FOOT_M,
                v_s: row.number::<f32>(line, vel, "v_Vel")? * FOOT_M,
                v_d: 0.0,
                a_s: row.number::<f32>(line, acc, "v_Acc")? * FOOT_M,
                a_d: 0.0,
                lane: -row.number::<i32>(line, lane, "Lane_ID")?,
            },
        };
        tracks.push(line, row.number(line, id, "Vehicle_ID")?, meta, point)
    })?;
    for points in tracks.points_mut() {
        let t: Vec<f64> = points.iter().map(|p| p.t).collect();
        let d: Vec<f32> = points.iter().map(|p| p.state.d).collect();
        let v_d = finite_differences(&t, &d);
        let a_d = finite_differences(&t, &v_d);
        for ((p, v), a) in points.iter_mut().zip(v_d).zip(a_d) {
            (p.state.v_d, p.state.a_d) = (v, a);
        }
    }
    Ok(Recording {
        name: file_stem(path),
        source: Source::Ngsim,
        sample_rate_hz: 1.0 / FRAME_S,
        tracks: tracks.finish()?,
    })
}

pub(crate) fn file_stem(path: &Path) -> String {
    path.file_stem().map_or_else(|| path.display().to_string(), |s| s.to_string_lossy().into_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    const HEADER: &str = "Vehicle_ID,Frame_ID,Total_Frames,Global_Time,Local_X,Local_Y,Global_X,Global_Y,v_Length,v_Width,v_Class,v_Vel,v_Acc,Lane_ID,Preceding,Following,Space_Headway,Time_Headway";

    fn write(dir: &tempfile::TempDir, body: &str) -> std::path::PathBuf {
        let path = dir.path().join("trajectories.csv");
        std::fs::write(&path, format!("{HEADER}\n{body}")).unwrap();
        path
    }

    /// Local_Y 100 ft, length 15 ft: s = 30.48 - 2.286 = 28.194 m; Local_X 6 ft: d = -1.8288 m;
    /// v 50 ft/s = 15.24 m/s; lane 2 -> -2. Lateral velocity: d goes from -1.8288 to -2.1336 m in
    /// 0.1 s, so v_d = -3.048 m/s.
    #[test]
    fn feet_become_metres_and_left_is_positive() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(&dir, "7,10,2,0,6,100,0,0,15,6,2,50,3,2,0,0,0,0\n7,11,2,0,7,105,0,0,15,6,2,50,3,2,0,0,0,0\n");
        let rec = load(&path).unwrap();
        assert_eq!(rec.name, "trajectories");
        let t = &rec.tracks[0];
        assert_eq!((t.id, t.points.len()), (7, 2));
        assert!((t.points[0].t - 1.0).abs() < 1e-9);
        let p = t.points[0].state;
        assert!((p.s - 28.194).abs() < 1e-4, "{}", p.s);
        assert!((p.d + 1.8288).abs() < 1e-5);
        assert!((p.v_s - 15.24).abs() < 1e-4);
        assert!((p.v_d + 3.048).abs() < 1e-3, "{}", p.v_d);
        assert_eq!(p.lane, -2);
        assert!((t.length - 4.572).abs() < 1e-5);
    }

    #[test]
    fn a_missing_column_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.csv");
        std::fs::write(&path, "Vehicle_ID,Frame_ID\n1,2\n").unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("x.csv:1") && err.contains("Local_X"), "{err}");
    }

    #[test]
    fn a_non_number_names_line_and_column() {
        let dir = tempfile::tempdir().unwrap();
        let path = write(&dir, "7,10,2,0,6,100,0,0,15,6,2,50,3,2,0,0,0,0\n7,11,2,0,6,abc,0,0,15,6,2,50,3,2,0,0,0,0\n");
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("trajectories.csv:3") && err.contains("Local_Y") && err.contains("abc"), "{err}");
    }

    #[test]
    fn duplicated_and_unsorted_frames_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let row = |f: u32| format!("7,{f},2,0,6,100,0,0,15,6,2,50,3,2,0,0,0,0\n");
        let err = load(&write(&dir, &(row(10) + &row(10)))).unwrap_err().to_string();
        assert!(err.contains(":3") && err.contains("duplicated frame"), "{err}");
        let err = load(&write(&dir, &(row(10) + &row(9)))).unwrap_err().to_string();
        assert!(err.contains(":3") && err.contains("out of order"), "{err}");
    }

    #[test]
    fn an_empty_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let err = load(&write(&dir, "")).unwrap_err();
        assert!(matches!(err, DataError::Empty { .. }), "{err}");
        let empty = dir.path().join("empty.csv");
        std::fs::write(&empty, "").unwrap();
        assert!(load(&empty).is_err());
    }

    #[test]
    fn a_missing_file_is_named() {
        let err = load(Path::new("/nonexistent/us101.csv")).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/us101.csv"), "{err}");
    }
}
