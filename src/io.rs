//! File I/O for the interchange format: the only place the library touches the filesystem.
//! Writes are atomic (temporary file + rename), so a failed run leaves nothing partial.

use crate::format::{parse_bytes, ParsedFile, Record, RecordError};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// (`error`, not `source`: the message already holds it, and a source would be printed
    /// again by every report that walks the chain)
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    /// Bad lines without `--skip-bad`: the first few, and how many in all.
    #[error("{}{}", .first.iter().map(|e| e.to_string()).collect::<Vec<_>>().join("\n"), if *.total > .first.len() { format!("\n… and {} more bad lines (use --skip-bad to skip them)", .total - .first.len()) } else { String::from("\n(use --skip-bad to skip bad lines)") })]
    BadInput { first: Vec<RecordError>, total: usize },
}

/// What reading a log kept and skipped.
#[derive(Debug, Default)]
pub struct LoadedLog {
    pub records: Vec<Record>,
    pub skipped: BTreeMap<&'static str, usize>,
    pub ignored_unknown_type: usize,
}

pub fn read_log(path: &Path, skip_bad: bool) -> Result<LoadedLog, LogError> {
    let bytes = std::fs::read(path).map_err(|error| LogError::Io { path: path.display().to_string(), error })?;
    parse_log(&path.display().to_string(), &bytes, skip_bad)
}

/// [`read_log`] for bytes already read (`name` is used in error messages).
pub fn parse_log(name: &str, bytes: &[u8], skip_bad: bool) -> Result<LoadedLog, LogError> {
    let ParsedFile { records, errors, ignored_unknown_type } = parse_bytes(name, bytes);
    let mut skipped = BTreeMap::new();
    if !errors.is_empty() {
        if !skip_bad {
            let total = errors.len();
            return Err(LogError::BadInput { first: errors.into_iter().take(10).collect(), total });
        }
        for e in &errors {
            *skipped.entry(e.kind.reason()).or_insert(0) += 1;
        }
    }
    Ok(LoadedLog { records: records.into_iter().map(|(_, r)| r).collect(), skipped, ignored_unknown_type })
}

pub fn write_atomic(path: &Path, contents: &str) -> Result<(), LogError> {
    let err = |error| LogError::Io { path: path.display().to_string(), error };
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("out")));
    std::fs::write(&tmp, contents).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}
