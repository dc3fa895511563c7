//! Reading the files the commands take: truth and pose records.

use crate::commands::solve::print_skipped;
use anyhow::{bail, Result};
use std::path::Path;
use swarmloc::io::read_log;
use swarmloc::model::format::{PoseRecord, Record, TruthRecord};

pub fn read_truth(path: &Path, skip_bad: bool) -> Result<Vec<TruthRecord>> {
    let log = read_log(path, skip_bad)?;
    print_skipped(&log);
    let t: Vec<TruthRecord> =
        log.records.into_iter().filter_map(|r| if let Record::Truth(t) = r { Some(t) } else { None }).collect();
    if t.is_empty() {
        bail!("{}: no truth records", path.display());
    }
    Ok(t)
}

pub fn read_poses(path: &Path, skip_bad: bool) -> Result<Vec<PoseRecord>> {
    let log = read_log(path, skip_bad)?;
    print_skipped(&log);
    Ok(log.records.into_iter().filter_map(|r| if let Record::Pose(p) = r { Some(p) } else { None }).collect())
}
