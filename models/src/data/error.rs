//! [`DataError`]: what went wrong reading or building data, with the file and line.

use std::path::PathBuf;

/// Why data could not be read, generated or built.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// A file could not be opened or read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A file's content is wrong at a known line.
    #[error("{path}:{line}: {problem}")]
    Malformed {
        /// The file.
        path: PathBuf,
        /// 1-based line number (0 when the problem concerns the whole file).
        line: u64,
        /// What is wrong.
        problem: String,
    },
    /// A file holds no data rows at all.
    #[error("{path}: the file holds no data")]
    Empty {
        /// The file.
        path: PathBuf,
    },
    /// An external program (SUMO, pip) failed.
    #[error("{program} failed: {problem}")]
    Tool {
        /// The program.
        program: String,
        /// What happened.
        problem: String,
    },
    /// A dataset cache is not readable by this build.
    #[error("dataset cache {path}: {problem}")]
    Cache {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        problem: String,
    },
}

impl DataError {
    #[cfg(feature = "datasets")]
    pub(crate) fn malformed(path: &std::path::Path, line: u64, problem: impl Into<String>) -> Self {
        Self::Malformed { path: path.to_owned(), line, problem: problem.into() }
    }

    pub(crate) fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> Self + '_ {
        move |source| Self::Io { path: path.to_owned(), source }
    }
}
