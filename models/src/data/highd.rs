//! HighD drone recordings: `XX_tracks.csv`, `XX_tracksMeta.csv`, `XX_recordingMeta.csv`.
//!
//! 25 Hz, metres. `x`, `y` are the top-left corner of the bounding box in image coordinates (`y`
//! grows downwards) and `width` is the box's extent along `x` (the vehicle length), `height`
//! across (its width); the reference point becomes the box centre. The two driving directions
//! run opposite ways and become two recordings (`XX-dir1`, `XX-dir2`), each turned so that `s`
//! grows in the driving direction and `d` is positive to the driver's left. Lane ids are negated
//! where needed so they grow to the left. HighD does not say who drives, so every vehicle is
//! [`AgentKind::Unknown`].

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use cogtraj_proto::AgentKind;

use super::assemble::{CsvTable, TrackAssembler, TrackMeta};
use super::{DataError, Recording, Source, State, TrackPoint};

fn part(dir: &Path, id: &str, name: &str) -> PathBuf {
    dir.join(format!("{id}_{name}.csv"))
}

/// Reads recording `id` (for example `"01"`) from `dir`: two recordings, one per direction (a
/// direction with no vehicle is left out).
///
/// # Errors
/// [`DataError`] naming the file, line and problem.
pub fn load(dir: &Path, id: &str) -> Result<Vec<Recording>, DataError> {
    let frame_rate = read_frame_rate(&part(dir, id, "recordingMeta"))?;
    let directions = read_directions(&part(dir, id, "tracksMeta"))?;
    let path = part(dir, id, "tracks");
    let table = CsvTable::open(&path, b',')?;
    let [frame, vid, x, y, w, h, vx, vy, ax, ay, lane] = table.require([
        "frame",
        "id",
        "x",
        "y",
        "width",
        "height",
        "xVelocity",
        "yVelocity",
        "xAcceleration",
        "yAcceleration",
        "laneId",
    ])?;
    let mut by_direction = [TrackAssembler::new(&path), TrackAssembler::new(&path)];
    table.for_each_row(|line, row| {
        let id: u32 = row.number(line, vid, "id")?;
        let direction = *directions
            .get(&id)
            .ok_or_else(|| DataError::malformed(&path, line, format!("vehicle {id} is not in the tracksMeta file")))?;
        // Direction 1 drives towards -x (upper half), direction 2 towards +x. Image y grows
        // downwards, so the driver's left is -y for direction 2 and +y for direction 1.
        let sign: f32 = if direction == 1 { -1.0 } else { 1.0 };
        let length: f32 = row.number(line, w, "width")?;
        let width: f32 = row.number(line, h, "height")?;
        let centre_x = row.number::<f32>(line, x, "x")? + length / 2.0;
        let centre_y = row.number::<f32>(line, y, "y")? + width / 2.0;
        let point = TrackPoint {
            t: row.number::<u64>(line, frame, "frame")? as f64 / frame_rate,
            state: State {
                s: sign * centre_x,
                d: -sign * centre_y,
                v_s: sign * row.number::<f32>(line, vx, "xVelocity")?,
                v_d: -sign * row.number::<f32>(line, vy, "yVelocity")?,
                a_s: sign * row.number::<f32>(line, ax, "xAcceleration")?,
                a_d: -sign * row.number::<f32>(line, ay, "yAcceleration")?,
                // Lane ids grow downwards: to the left for direction 1, to the right for direction 2.
                lane: if direction == 1 { 1 } else { -1 } * row.number::<i32>(line, lane, "laneId")?,
            },
        };
        let meta = TrackMeta { kind: AgentKind::Unknown, profile: None, length, width };
        by_direction[usize::from(direction == 2)].push(line, id, meta, point)
    })?;
    let mut recordings = Vec::new();
    for (k, tracks) in by_direction.into_iter().enumerate() {
        match tracks.finish() {
            Ok(tracks) => recordings.push(Recording {
                name: format!("highd-{id}-dir{}", k + 1),
                source: Source::HighD,
                sample_rate_hz: frame_rate,
                tracks,
            }),
            Err(DataError::Empty { .. }) => {}
            Err(other) => return Err(other),
        }
    }
    if recordings.is_empty() {
        return Err(DataError::Empty { path });
    }
    Ok(recordings)
}

fn read_frame_rate(path: &Path) -> Result<f64, DataError> {
    let table = CsvTable::open(path, b',')?;
    let [rate] = table.require(["frameRate"])?;
    let mut found = None;
    table.for_each_row(|line, row| {
        let value: f64 = row.number(line, rate, "frameRate")?;
        if !(value.is_finite() && value > 0.0) {
            return Err(DataError::malformed(path, line, format!("frameRate {value} is not a positive rate")));
        }
        found.get_or_insert(value);
        Ok(())
    })?;
    found.ok_or_else(|| DataError::Empty { path: path.to_owned() })
}

fn read_directions(path: &Path) -> Result<HashMap<u32, u8>, DataError> {
    let table = CsvTable::open(path, b',')?;
    let [id, direction] = table.require(["id", "drivingDirection"])?;
    let mut out = HashMap::new();
    table.for_each_row(|line, row| {
        let d: u8 = row.number(line, direction, "drivingDirection")?;
        if d != 1 && d != 2 {
            return Err(DataError::malformed(path, line, format!("drivingDirection {d} is neither 1 nor 2")));
        }
        if out.insert(row.number(line, id, "id")?, d).is_some() {
            return Err(DataError::malformed(path, line, "vehicle listed twice"));
        }
        Ok(())
    })?;
    if out.is_empty() {
        return Err(DataError::Empty { path: path.to_owned() });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TRACKS: &str = "frame,id,x,y,width,height,xVelocity,yVelocity,xAcceleration,yAcceleration,frontSightDistance,backSightDistance,dhw,thw,ttc,precedingXVelocity,precedingId,followingId,leftPrecedingId,leftAlongsideId,leftFollowingId,rightPrecedingId,rightAlongsideId,rightFollowingId,laneId";

    fn write_recording(dir: &Path, tracks_body: &str) {
        std::fs::write(part(dir, "01", "recordingMeta"), "id,frameRate,locationId\n1,25,2\n").unwrap();
        std::fs::write(
            part(dir, "01", "tracksMeta"),
            "id,width,height,class,drivingDirection\n1,4.0,2.0,Car,2\n2,4.0,2.0,Car,1\n",
        )
        .unwrap();
        std::fs::write(part(dir, "01", "tracks"), format!("{TRACKS}\n{tracks_body}")).unwrap();
    }

    /// Vehicle 1 drives to +x: corner (100, 10), box 4 x 2 -> centre (102, 11): s = 102, d = -11.
    /// Vehicle 2 drives to -x at -30 m/s: corner (200, 2) -> centre (202, 3): s = -202, d = 3,
    /// v_s = +30. Frame 50 at 25 Hz is t = 2 s.
    #[test]
    fn both_directions_drive_forward_from_the_box_centre() {
        let dir = tempfile::tempdir().unwrap();
        let row = |f: u32, id: u32, x: f32, y: f32, vx: f32, lane: u32| {
            format!("{f},{id},{x},{y},4.0,2.0,{vx},0.5,0.1,0.0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,{lane}\n")
        };
        write_recording(dir.path(), &(row(50, 1, 100.0, 10.0, 30.0, 5) + &row(50, 2, 200.0, 2.0, -30.0, 2)));
        let recs = load(dir.path(), "01").unwrap();
        assert_eq!(recs.len(), 2);
        let dir1 = recs.iter().find(|r| r.name == "highd-01-dir1").unwrap();
        let dir2 = recs.iter().find(|r| r.name == "highd-01-dir2").unwrap();
        let p2 = dir2.tracks[0].points[0].state;
        assert_eq!((p2.s, p2.d, p2.v_s, p2.v_d, p2.lane), (102.0, -11.0, 30.0, -0.5, -5));
        assert!((dir2.tracks[0].points[0].t - 2.0).abs() < 1e-12);
        let p1 = dir1.tracks[0].points[0].state;
        assert_eq!((p1.s, p1.d, p1.v_s, p1.v_d, p1.lane), (-202.0, 3.0, 30.0, 0.5, 2));
        assert_eq!(dir1.tracks[0].kind, AgentKind::Unknown);
    }

    #[test]
    fn a_vehicle_missing_from_the_meta_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        write_recording(dir.path(), "1,9,0,0,4,2,30,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,2\n");
        let err = load(dir.path(), "01").unwrap_err().to_string();
        assert!(err.contains("01_tracks.csv:2") && err.contains("vehicle 9"), "{err}");
    }

    #[test]
    fn missing_files_and_columns_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let err = load(dir.path(), "01").unwrap_err().to_string();
        assert!(err.contains("01_recordingMeta.csv"), "{err}");
        write_recording(dir.path(), "");
        std::fs::write(part(dir.path(), "01", "tracks"), "frame,id,x\n1,1,0\n").unwrap();
        let err = load(dir.path(), "01").unwrap_err().to_string();
        assert!(err.contains("missing column `y`"), "{err}");
    }

    #[test]
    fn an_empty_tracks_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        write_recording(dir.path(), "");
        assert!(matches!(load(dir.path(), "01"), Err(DataError::Empty { .. })));
    }
}
