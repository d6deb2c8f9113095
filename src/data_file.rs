//! Reading the project's RON data files (robot descriptions, scenarios) with errors that name the
//! file, the place or field, and the reason.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// Why a data file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum DataFileError {
    /// The file could not be read.
    #[error("{file}: cannot read: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// The text is not valid (syntax, an unknown or missing field, a wrong type).
    #[error("{file}:{line}:{column}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// 1-based line of the problem.
        line: usize,
        /// 1-based column of the problem.
        column: usize,
        /// What the parser says, which names the field.
        message: String,
    },
    /// A value is out of range or refers to something that does not exist.
    #[error("{file}: field `{field}`: {reason}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The path of the field, e.g. `joints[1].limits`.
        field: String,
        /// Why it is wrong.
        reason: String,
    },
}

/// Reads a whole file as text.
pub fn read_text(path: &Path) -> Result<String, DataFileError> {
    std::fs::read_to_string(path).map_err(|source| DataFileError::Io {
        file: path.to_path_buf(),
        source,
    })
}

/// Parses RON text; `file` names it in errors.
pub fn parse_ron<T: DeserializeOwned>(text: &str, file: &Path) -> Result<T, DataFileError> {
    ron::from_str(text).map_err(|e| DataFileError::Parse {
        file: file.to_path_buf(),
        line: e.span.start.line,
        column: e.span.start.col,
        message: e.code.to_string(),
    })
}

/// An [`DataFileError::Invalid`] for `file` from a (field, reason) pair.
pub fn invalid(file: &Path, (field, reason): (String, String)) -> DataFileError {
    DataFileError::Invalid {
        file: file.to_path_buf(),
        field,
        reason,
    }
}
