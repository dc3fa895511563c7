//! `swarmloc calibrate`: the range calibration `d = a·r + b` fitted to survey samples.

use anyhow::{Context, Result};
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct CalibrateArgs {
    /// TSV with a header `range  distance` (raw range, true distance), one sample per row.
    #[arg(long)]
    pub samples: PathBuf,
    #[arg(long)]
    pub json: bool,
}

pub fn run(a: CalibrateArgs) -> Result<()> {
    let text = std::fs::read_to_string(&a.samples).with_context(|| format!("reading {}", a.samples.display()))?;
    let name = a.samples.display().to_string();
    let mut pairs = Vec::new();
    for (line, row) in swarmloc::selfloc::parse_tsv(&name, &text, &["range", "distance"])? {
        let num = |i: usize, col: &str| -> Result<f64> {
            row[i]
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .with_context(|| format!("{name}:{line}: column '{col}': not a finite number: {:?}", row[i]))
        };
        pairs.push((num(0, "range")?, num(1, "distance")?));
    }
    let (ca, cb) = swarmloc::tracking::fit_calibration(&pairs)
        .with_context(|| format!("{name}: need two or more distinct ranges"))?;
    let rms = (pairs.iter().map(|(r, d)| (ca * r + cb - d).powi(2)).sum::<f64>() / pairs.len() as f64).sqrt();
    if a.json {
        println!("{}", serde_json::json!({ "a": ca, "b": cb, "samples": pairs.len(), "rms_residual_m": rms }));
    } else {
        println!("d = {ca:.5}·r {cb:+.5} m from {} samples (RMS residual {rms:.4} m)", pairs.len());
    }
    Ok(())
}
