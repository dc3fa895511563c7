//! File I/O for the interchange format: the only place the library touches the filesystem.
//! Writes are atomic (temporary file + rename), so a failed run leaves nothing partial.

use crate::model::format::{parse_bytes, ParsedFile, Record, RecordError};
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
    /// Angles rounded just past their interval, clamped ([`crate::model::format::ANGLE_ROUNDING_RAD`]).
    pub clamped_angles: usize,
    /// A last line cut short (its writer was killed mid-line), left out.
    pub torn_last_line: Option<usize>,
}

pub fn read_log(path: &Path, skip_bad: bool) -> Result<LoadedLog, LogError> {
    let bytes = std::fs::read(path).map_err(|error| LogError::Io { path: path.display().to_string(), error })?;
    parse_log(&path.display().to_string(), &bytes, skip_bad)
}

/// [`read_log`] for bytes already read (`name` is used in error messages).
pub fn parse_log(name: &str, bytes: &[u8], skip_bad: bool) -> Result<LoadedLog, LogError> {
    let ParsedFile { records, errors, ignored_unknown_type, clamped_angles, torn_last_line } = parse_bytes(name, bytes);
    if let Some(line) = torn_last_line {
        tracing::warn!(file = name, line, "the last line is cut short (its writer stopped mid-line): left out");
    }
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
    Ok(LoadedLog {
        records: records.into_iter().map(|(_, r)| r).collect(),
        skipped,
        ignored_unknown_type,
        clamped_angles,
        torn_last_line,
    })
}

pub fn write_atomic(path: &Path, contents: &str) -> Result<(), LogError> {
    let err = |error| LogError::Io { path: path.display().to_string(), error };
    let tmp = path.with_extension(format!("{}.tmp", path.extension().and_then(|e| e.to_str()).unwrap_or("out")));
    std::fs::write(&tmp, contents).map_err(err)?;
    std::fs::rename(&tmp, path).map_err(err)
}

/// A config file that could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: {error}")]
    Io { path: String, error: std::io::Error },
    #[error("{path}: invalid config: {error}")]
    Invalid { path: String, error: String },
    #[error(transparent)]
    Scenario(#[from] crate::sim::SimError),
}

/// A TOML config file, with the file named in errors.
pub fn load_toml<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ConfigError> {
    let text =
        std::fs::read_to_string(path).map_err(|error| ConfigError::Io { path: path.display().to_string(), error })?;
    toml::from_str(&text).map_err(|e| ConfigError::Invalid { path: path.display().to_string(), error: e.to_string() })
}

/// The config at `path`, or the defaults.
pub fn config_or_default<T: serde::de::DeserializeOwned + Default>(path: Option<&Path>) -> Result<T, ConfigError> {
    Ok(path.map(load_toml).transpose()?.unwrap_or_default())
}

/// The simulation config a scenario names: its preset, then its file's fields over the
/// preset's, then its flags.
pub fn scenario_config(a: &crate::sim::ScenarioArgs) -> Result<crate::sim::SimConfig, ConfigError> {
    let mut cfg = crate::sim::SimConfig::preset(&a.preset)?;
    if let Some(p) = &a.config {
        let path = p.display().to_string();
        let invalid = |e: &dyn std::fmt::Display| ConfigError::Invalid { path: path.clone(), error: e.to_string() };
        let text = std::fs::read_to_string(p).map_err(|error| ConfigError::Io { path: path.clone(), error })?;
        let mut base = toml::Value::try_from(&cfg).map_err(|e| invalid(&e))?;
        let over: toml::Value = toml::from_str(&text).map_err(|e| invalid(&e))?;
        if let (Some(b), toml::Value::Table(o)) = (base.as_table_mut(), over) {
            for (k, v) in o {
                b.insert(k, v);
            }
        }
        cfg = base.try_into().map_err(|e| invalid(&e))?;
    }
    Ok(a.apply(cfg))
}
