//! The dataset cache: a [`Dataset`] in one versioned binary file (`.cgds`), so training and
//! evaluation never re-parse the sources.
//!
//! The file is the cogtraj envelope (magic, schema version, kind "dataset") and the dataset in
//! bincode, written by `cogtraj_proto::codec` like every other encoded value of the project. A
//! file of another version, another kind or cut short is refused with a clear error.

use std::io::BufWriter;
use std::path::Path;

use cogtraj_proto::codec::{self, MessageKind};

use super::DataError;
use super::windows::Dataset;

/// File extension of dataset caches.
pub const EXTENSION: &str = "cgds";

/// Writes `dataset` to `path` (through a temporary file, so a crash never leaves half a cache).
///
/// # Errors
/// [`DataError::Io`] when the file cannot be written.
pub fn save(dataset: &Dataset, path: &Path) -> Result<(), DataError> {
    let tmp = path.with_extension("cgds.tmp");
    let file = std::fs::File::create(&tmp).map_err(DataError::io(&tmp))?;
    let mut out = BufWriter::new(file);
    codec::encode_file_value(MessageKind::Dataset, dataset, &mut out)
        .map_err(|e| DataError::Cache { path: tmp.clone(), problem: e.to_string() })?;
    out.into_inner().map_err(|e| DataError::Io { path: tmp.clone(), source: e.into_error() })?;
    std::fs::rename(&tmp, path).map_err(DataError::io(path))
}

/// Reads a dataset cache.
///
/// # Errors
/// [`DataError::Io`] when the file cannot be read, [`DataError::Cache`] when it is not a dataset
/// cache of this version.
pub fn load(path: &Path) -> Result<Dataset, DataError> {
    let bytes = std::fs::read(path).map_err(DataError::io(path))?;
    codec::decode_file_value(MessageKind::Dataset, &bytes)
        .map_err(|e| DataError::Cache { path: path.to_owned(), problem: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::data::windows::DatasetSpec;

    #[test]
    fn a_dataset_round_trips_and_a_truncated_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("d.cgds");
        let dataset = Dataset { spec: DatasetSpec::default(), scenes: vec![], windows: vec![] };
        save(&dataset, &path).unwrap();
        assert_eq!(load(&path).unwrap(), dataset);
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 1]).unwrap();
        assert!(matches!(load(&path), Err(DataError::Cache { .. })));
        std::fs::write(&path, b"PK\x03\x04 a zip file").unwrap();
        let err = load(&path).unwrap_err().to_string();
        assert!(err.contains("magic"), "{err}");
        assert!(matches!(load(&dir.path().join("missing.cgds")), Err(DataError::Io { .. })));
    }
}
