//! [`TrackAssembler`]: collects rows into tracks, refusing frames that repeat or go back in time.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use cogtraj_proto::AgentKind;

use super::{DataError, DriverProfile, Track, TrackPoint};

/// What a track carries besides its points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackMeta {
    /// Who drives.
    pub kind: AgentKind,
    /// Driver model, where known.
    pub profile: Option<DriverProfile>,
    /// Length, metres.
    pub length: f32,
    /// Width, metres.
    pub width: f32,
}

/// Builds tracks from rows that arrive in file order.
pub struct TrackAssembler {
    path: PathBuf,
    tracks: BTreeMap<u32, (TrackMeta, Vec<TrackPoint>)>,
}

impl TrackAssembler {
    /// An assembler for rows of `path` (named in errors).
    pub fn new(path: &Path) -> Self {
        Self { path: path.to_owned(), tracks: BTreeMap::new() }
    }

    /// Adds the row at `line` for vehicle `id`.
    ///
    /// # Errors
    /// [`DataError::Malformed`] when the vehicle already has a point at this time (a duplicated
    /// frame) or a later one (frames out of order), or a value is not finite.
    pub fn push(&mut self, line: u64, id: u32, meta: TrackMeta, point: TrackPoint) -> Result<(), DataError> {
        let st = &point.state;
        let values = [st.s, st.d, st.v_s, st.v_d, st.a_s, st.a_d, meta.length, meta.width];
        if !point.t.is_finite() || values.iter().any(|v| !v.is_finite()) {
            return Err(DataError::malformed(
                &self.path,
                line,
                format!("vehicle {id}: a value is not a finite number"),
            ));
        }
        let (_, points) = self.tracks.entry(id).or_insert_with(|| (meta, Vec::new()));
        if let Some(last) = points.last() {
            if point.t == last.t {
                return Err(DataError::malformed(
                    &self.path,
                    line,
                    format!("vehicle {id}: duplicated frame at t = {} s", point.t),
                ));
            }
            if point.t < last.t {
                return Err(DataError::malformed(
                    &self.path,
                    line,
                    format!("vehicle {id}: frames out of order (t = {} s after t = {} s)", point.t, last.t),
                ));
            }
        }
        points.push(point);
        Ok(())
    }

    /// Mutable access to the points gathered for every vehicle, for derived quantities.
    pub fn points_mut(&mut self) -> impl Iterator<Item = &mut Vec<TrackPoint>> {
        self.tracks.values_mut().map(|(_, p)| p)
    }

    /// The tracks, ordered by id.
    ///
    /// # Errors
    /// [`DataError::Empty`] when no row was added.
    pub fn finish(self) -> Result<Vec<Track>, DataError> {
        if self.tracks.is_empty() {
            return Err(DataError::Empty { path: self.path });
        }
        Ok(self
            .tracks
            .into_iter()
            .map(|(id, (m, points))| Track {
                id,
                kind: m.kind,
                profile: m.profile,
                length: m.length,
                width: m.width,
                points,
            })
            .collect())
    }
}

/// A CSV file opened with its header row indexed by column name.
pub struct CsvTable {
    path: PathBuf,
    reader: csv::Reader<std::fs::File>,
    columns: Vec<String>,
}

impl CsvTable {
    /// Opens `path` with the given delimiter.
    ///
    /// # Errors
    /// [`DataError::Io`] when it cannot be opened, [`DataError::Empty`] when it has no header.
    pub fn open(path: &Path, delimiter: u8) -> Result<Self, DataError> {
        let file = std::fs::File::open(path).map_err(DataError::io(path))?;
        let mut reader = csv::ReaderBuilder::new().delimiter(delimiter).trim(csv::Trim::All).from_reader(file);
        let headers = reader.headers().map_err(|e| DataError::malformed(path, 1, e.to_string()))?;
        let columns: Vec<String> = headers.iter().map(str::to_owned).collect();
        if columns.iter().all(String::is_empty) {
            return Err(DataError::Empty { path: path.to_owned() });
        }
        Ok(Self { path: path.to_owned(), reader, columns })
    }

    /// The position of each named column.
    ///
    /// # Errors
    /// [`DataError::Malformed`] naming the first missing column.
    pub fn require<const N: usize>(&self, names: [&str; N]) -> Result<[usize; N], DataError> {
        let mut out = [0; N];
        for (slot, name) in out.iter_mut().zip(names) {
            *slot = self.column(name).ok_or_else(|| {
                DataError::malformed(
                    &self.path,
                    1,
                    format!("missing column `{name}` (found: {})", self.columns.join(", ")),
                )
            })?;
        }
        Ok(out)
    }

    /// The position of a column, if present.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// Calls `row` for every data row with its 1-based line number.
    ///
    /// # Errors
    /// [`DataError::Malformed`] for a row the CSV reader refuses, or whatever `row` returns.
    pub fn for_each_row(
        mut self,
        mut row: impl FnMut(u64, &Row<'_>) -> Result<(), DataError>,
    ) -> Result<(), DataError> {
        let mut record = csv::StringRecord::new();
        loop {
            let line = self.reader.position().line() + 1;
            match self.reader.read_record(&mut record) {
                Ok(false) => return Ok(()),
                Ok(true) => {
                    row(record.position().map_or(line, |p| p.line()), &Row { path: &self.path, record: &record })?
                }
                Err(e) => return Err(DataError::malformed(&self.path, line, e.to_string())),
            }
        }
    }
}

/// One CSV data row.
pub struct Row<'a> {
    path: &'a Path,
    record: &'a csv::StringRecord,
}

impl Row<'_> {
    /// The text of a column.
    pub fn text(&self, line: u64, column: usize) -> Result<&str, DataError> {
        self.record
            .get(column)
            .ok_or_else(|| DataError::malformed(self.path, line, format!("row has only {} fields", self.record.len())))
    }

    /// A column parsed as a number.
    pub fn number<T: std::str::FromStr>(&self, line: u64, column: usize, name: &str) -> Result<T, DataError> {
        let text = self.text(line, column)?;
        text.parse()
            .map_err(|_| DataError::malformed(self.path, line, format!("column `{name}`: `{text}` is not a number")))
    }
}
