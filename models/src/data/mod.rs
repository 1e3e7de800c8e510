//! Data: trajectories from recorded and simulated traffic, and the windows the model learns from.
//!
//! Every source is read into one representation, [`Recording`]s of [`Track`]s of timed road-aligned
//! states. Loaders: [`ngsim`] (trajectory CSV), [`highd`] (tracks, tracksMeta, recordingMeta),
//! [`commonroad`] (2020a scenario XML), [`fcd`] (SUMO floating-car data CSV); [`sumo`] generates
//! mixed-autonomy traffic with Eclipse SUMO. [`windows`] resamples recordings to 5 Hz and cuts
//! the 16 + 25 step windows with their neighbour grid and maneuver labels; [`split`] assigns
//! vehicles to train / validation / test; [`cache`] stores a [`windows::Dataset`] in a compact
//! versioned file; [`stats`] summarises it and [`compare`] sets two datasets' traffic side by side.

#[cfg(feature = "datasets")]
mod assemble;
pub mod cache;
#[cfg(feature = "datasets")]
pub mod commonroad;
pub mod compare;
mod error;
#[cfg(feature = "datasets")]
pub mod fcd;
pub mod folds;
#[cfg(feature = "datasets")]
pub mod highd;
#[cfg(feature = "datasets")]
pub mod ngsim;
pub mod split;
pub mod stats;
#[cfg(feature = "datasets")]
pub mod sumo;
mod track;
pub mod windows;

pub use error::DataError;

#[cfg(feature = "datasets")]
use std::path::{Path, PathBuf};

#[cfg(feature = "datasets")]
use rayon::prelude::*;

#[cfg(feature = "datasets")]
/// Reads whatever `path` is: a CommonRoad `.xml` file or a directory of them, an NGSIM `.csv`
/// file, or a HighD directory (every `XX_tracks.csv` with its meta files). Files of a directory
/// are read in parallel and returned in file-name order.
///
/// # Errors
/// The first [`DataError`] of any file, or [`DataError::Empty`] when a directory holds none of
/// these files.
pub fn read_path(path: &Path) -> Result<Vec<Recording>, DataError> {
    if path.is_file() {
        return match path.extension().and_then(|e| e.to_str()) {
            Some("xml") => Ok(vec![commonroad::load(path)?]),
            Some("csv") => Ok(vec![ngsim::load(path)?]),
            _ => Err(DataError::malformed(path, 0, "expected a .xml (CommonRoad) or .csv (NGSIM) file")),
        };
    }
    let mut entries: Vec<PathBuf> =
        std::fs::read_dir(path).map_err(DataError::io(path))?.filter_map(|e| e.ok().map(|e| e.path())).collect();
    entries.sort();
    let per_file: Vec<Result<Vec<Recording>, DataError>> = entries
        .par_iter()
        .map(|entry| {
            let name = entry.file_name().and_then(|n| n.to_str()).unwrap_or("");
            if name.ends_with(".xml") {
                commonroad::load(entry).map(|r| vec![r])
            } else if let Some(id) = name.strip_suffix("_tracks.csv") {
                highd::load(path, id)
            } else {
                Ok(Vec::new())
            }
        })
        .collect();
    let mut recordings = Vec::new();
    for result in per_file {
        recordings.extend(result?);
    }
    if recordings.is_empty() {
        return Err(DataError::Empty { path: path.to_owned() });
    }
    Ok(recordings)
}
pub use track::{DriverProfile, Recording, Source, State, Track, TrackPoint, finite_differences};
