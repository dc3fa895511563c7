//! `swarmloc track`: a moving tag tracked against anchors, offline on a preset or online on records.

use crate::table::table;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::time::Instant;
use swarmloc::io::{read_log, write_atomic, LogError};
use swarmloc::model::format::{to_jsonl, PoseRecord, Record};

#[derive(Args, Debug)]
pub struct TrackArgs {
    /// Online mode: interchange records, one per line, from a file or `-` (stdin): ranges
    /// between the tag and the anchors, and attitudes. One pose record is printed per range.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Anchor records (e.g. `selfloc`'s output) for `--input`.
    #[arg(long)]
    pub anchors: Option<PathBuf>,
    /// Skip bad input lines (counted) instead of stopping with exit code 2.
    #[arg(long)]
    pub skip_bad: bool,
    /// With a preset: also write the simulated ranges (and anchors) as an interchange log, and
    /// the tag's truth per range as pose records.
    #[arg(long)]
    pub write_log: Option<PathBuf>,
    #[arg(long)]
    pub write_truth: Option<PathBuf>,
    #[arg(long, value_enum, default_value = "uav-circle")]
    pub preset: swarmloc::tracking::TrackPreset,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long, default_value_t = 60.0)]
    pub duration_s: f64,
    #[arg(long, default_value_t = 33.0)]
    pub rate_hz: f64,
    #[arg(long, default_value_t = 0.05)]
    pub range_std_m: f64,
    /// Tracker TOML (window, iterations, speed/acceleration bounds, …).
    #[arg(long)]
    pub config: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: TrackArgs) -> Result<()> {
    let cfg: swarmloc::tracking::TrackerConfig = match &a.config {
        Some(p) => swarmloc::io::load_toml(p)?,
        None => Default::default(),
    };
    if let Some(input) = &a.input {
        return track_online(input, a.anchors.as_deref(), a.skip_bad, &cfg);
    }
    if !(a.duration_s > 2.0 && a.rate_hz > 0.0 && a.range_std_m >= 0.0) {
        bail!("need --duration-s > 2, --rate-hz > 0, --range-std-m >= 0");
    }
    let sc = swarmloc::tracking::simulate_track(a.preset, a.seed, a.duration_s, a.rate_hz, a.range_std_m);
    if let Some(path) = &a.write_log {
        let (ca, cb) = swarmloc::tracking::fit_calibration(&sc.calibration).unwrap_or((1.0, 0.0));
        let mut recs: Vec<Record> = sc
            .anchors
            .iter()
            .enumerate()
            .map(|(k, p)| {
                Record::Anchor(swarmloc::model::format::AnchorRecord {
                    id: format!("a{k}"),
                    x: p.x,
                    y: p.y,
                    z: p.z,
                    std_m: None,
                })
            })
            .collect();
        recs.extend(sc.ranges.iter().map(|o| {
            Record::Range(swarmloc::model::format::RangeRecord {
                t: o.t,
                from: "tag".into(),
                to: format!("a{}", o.anchor),
                range_m: ca * o.range_m + cb, // calibrated, as a device driver would deliver
                range_std_m: Some(a.range_std_m.max(1e-3)),
                azimuth_rad: None,
                elevation_rad: None,
                angle_std_rad: None,
                los: Some(true),
            })
        }));
        write_atomic(path, &to_jsonl(&recs))?;
    }
    if let Some(path) = &a.write_truth {
        let recs: Vec<Record> = sc
            .ranges
            .iter()
            .zip(&sc.truth)
            .map(|(o, p)| {
                Record::Pose(PoseRecord {
                    t: o.t,
                    id: "tag".into(),
                    x: p.x,
                    y: p.y,
                    z: p.z,
                    roll_rad: None,
                    pitch_rad: None,
                    yaw_rad: None,
                    std_m: None,
                    subgraph: "truth".into(),
                    anchored: true,
                })
            })
            .collect();
        write_atomic(path, &to_jsonl(&recs))?;
    }
    let t0 = Instant::now();
    let (methods, (ca, cb)) = swarmloc::tracking::run_track(&sc, &cfg, 2.0);
    let per_update_us = t0.elapsed().as_secs_f64() * 1e6 / sc.ranges.len().max(1) as f64;
    if a.json {
        println!(
            "{}",
            serde_json::json!({ "preset": format!("{:?}", a.preset), "updates": sc.ranges.len(), "calibration": { "a": ca, "b": cb },
                "us_per_update_all_methods": per_update_us, "methods": methods })
        );
        return Ok(());
    }
    println!(
        "{:?}: {} ranges at {} Hz over {} s, σ {} m; calibration d = {:.4}·r {:+.4} m; {:.0} µs per update (all three methods)",
        a.preset, sc.ranges.len(), a.rate_hz, a.duration_s, a.range_std_m, ca, cb, per_update_us
    );
    let rows: Vec<Vec<String>> = methods
        .iter()
        .map(|m| {
            vec![
                m.name.clone(),
                format!("{:.1}", 100.0 * m.mean_abs_x_m),
                format!("{:.1}", 100.0 * m.mean_abs_y_m),
                format!("{:.1}", 100.0 * m.mean_abs_z_m),
                format!("{:.1}", 100.0 * m.p75_3d_m),
            ]
        })
        .collect();
    print!("{}", table(&["method", "mean |x| cm", "mean |y| cm", "mean |z| cm", "p75 3D cm"], &rows));
    Ok(())
}

/// Online tracking over a stream of interchange records: bounded work per update, one pose
/// record (JSON line) per range on stdout, flushed as it goes.
fn track_online(
    input: &Path,
    anchors: Option<&Path>,
    skip_bad: bool,
    cfg: &swarmloc::tracking::TrackerConfig,
) -> Result<()> {
    use std::io::{BufRead, Write};
    let mut anchor_ids: Vec<String> = Vec::new();
    let mut anchor_pos = Vec::new();
    if let Some(p) = anchors {
        for r in read_log(p, skip_bad)?.records {
            if let Record::Anchor(a) = r {
                anchor_ids.push(a.id);
                anchor_pos.push(swarmloc::model::geometry::Vec3::new(a.x, a.y, a.z));
            }
        }
    }
    let reader: Box<dyn BufRead> = if input == Path::new("-") {
        Box::new(std::io::BufReader::new(std::io::stdin()))
    } else {
        Box::new(std::io::BufReader::new(
            std::fs::File::open(input).with_context(|| format!("opening {}", input.display()))?,
        ))
    };
    let name = input.display().to_string();
    let mut tracker: Option<swarmloc::tracking::GraphTracker> = None;
    let mut tag: Option<String> = None;
    let mut attitude: Option<(f64, f64, Option<f64>)> = None;
    let mut skipped = 0usize;
    let mut unattributed = 0usize;
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (k, line) in reader.split(b'\n').enumerate() {
        let line = line.with_context(|| format!("reading {name}"))?;
        let mut parsed = swarmloc::model::format::parse_bytes(&name, &line);
        if let Some(e) = parsed.errors.pop() {
            let e = swarmloc::model::format::RecordError { line: k + 1, ..e };
            if skip_bad {
                skipped += 1;
                continue;
            }
            return Err(LogError::BadInput { first: vec![e], total: 1 }.into());
        }
        for (_, rec) in parsed.records {
            match rec {
                Record::Anchor(a) if tracker.is_none() => {
                    anchor_ids.push(a.id);
                    anchor_pos.push(swarmloc::model::geometry::Vec3::new(a.x, a.y, a.z));
                }
                Record::Attitude(a) if tag.as_deref().is_none_or(|t| t == a.node) => {
                    attitude = Some((a.roll_rad, a.pitch_rad, a.yaw_rad))
                }
                Record::Range(r) => {
                    // the tag is whichever end is not an anchor
                    let (who, anchor) = match (
                        anchor_ids.iter().position(|x| *x == r.to),
                        anchor_ids.iter().position(|x| *x == r.from),
                    ) {
                        (Some(j), None) => (r.from.clone(), j),
                        (None, Some(j)) => (r.to.clone(), j),
                        _ => {
                            unattributed += 1; // anchor-to-anchor, or no known anchor at either end
                            continue;
                        }
                    };
                    if tag.as_ref().is_some_and(|t| *t != who) {
                        continue; // one tag per stream
                    }
                    tag.get_or_insert(who.clone());
                    if anchor_ids.len() < 4 {
                        bail!("{name}:{}: tracking needs at least 4 anchors before the first range (got {}); give them with --anchors or earlier in the stream", k + 1, anchor_ids.len());
                    }
                    let tr = tracker
                        .get_or_insert_with(|| swarmloc::tracking::GraphTracker::new(anchor_pos.clone(), cfg.clone()));
                    let p = tr.push_range(swarmloc::tracking::RangeObs { t: r.t, anchor, range_m: r.range_m });
                    let (roll, pitch, yaw) = attitude.map_or((None, None, None), |(r, p, y)| (Some(r), Some(p), y));
                    let pose = Record::Pose(PoseRecord {
                        t: r.t,
                        id: who,
                        x: p.x,
                        y: p.y,
                        z: p.z,
                        roll_rad: roll,
                        pitch_rad: pitch,
                        yaw_rad: yaw,
                        std_m: None,
                        subgraph: "track".into(),
                        anchored: true,
                    });
                    writeln!(out, "{}", swarmloc::model::format::to_line(&pose))?;
                    out.flush()?;
                }
                _ => {}
            }
        }
    }
    if skipped > 0 {
        eprintln!("skipped {skipped} bad lines");
    }
    if tracker.is_none() && unattributed > 0 {
        bail!("{name}: {unattributed} range records but none between a tag and a known anchor (give anchors with --anchors or as anchor records first)");
    }
    if unattributed > 0 {
        eprintln!("ignored {unattributed} range records not between the tag and a known anchor");
    }
    Ok(())
}
