//! Anchor self-localisation on the real PLANT dataset (Corbalán et al.), read from
//! `../shared/data/selfloc-plant/` beside the checkout; skipped with a message when absent.
//!
//! The targets: mean ≤ 0.25 m and max ≤ 0.5 m with anchors 10, 14, 22, 34 known (2D,
//! known heights). Also checks that the paper's plain method (uniform weights, no robust
//! reweighting) is reproduced: mean 0.44 m in the paper.

use std::path::PathBuf;
use std::process::Command;

fn data() -> Option<PathBuf> {
    let d = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/selfloc-plant");
    if d.join("rng.tsv").exists() && d.join("deployment.tsv").exists() {
        Some(d)
    } else {
        eprintln!("PLANT data not found at {} — skipping (CI always has it)", d.display());
        None
    }
}

fn selfloc(extra: &[&str]) -> serde_json::Value {
    let d = data().unwrap();
    let out_file = std::env::temp_dir().join(format!("swarmloc-plant-{}-{}.jsonl", std::process::id(), extra.join("")));
    let out = Command::new(env!("CARGO_BIN_EXE_swarmloc"))
        .args(["selfloc", "--samples"])
        .arg(d.join("rng.tsv"))
        .arg("--deployment")
        .arg(d.join("deployment.tsv"))
        .args(["--known", "10,14,22,34", "--known-heights", "--dims", "2", "--json", "--output"])
        .arg(&out_file)
        .args(extra)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let anchors = std::fs::read_to_string(&out_file).unwrap();
    assert_eq!(anchors.lines().count(), 28, "one anchor record per anchor, known ones included");
    let _ = std::fs::remove_file(&out_file);
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn plant_robust_selfloc_accuracy() {
    if data().is_none() {
        return;
    }
    let r = selfloc(&[]);
    let (mean, max) = (r["mean_error_m"].as_f64().unwrap(), r["max_error_m"].as_f64().unwrap());
    assert!(mean <= 0.25 && max <= 0.5, "{r}");
    assert_eq!(r["links"], 102);
}

#[test]
fn plant_plain_smacof_reproduces_the_paper() {
    if data().is_none() {
        return;
    }
    // the paper: mean 0.44 m, sigma 0.23 m, p90 0.72 m, max about 1 m
    let r = selfloc(&["--robust-passes", "0", "--uniform-weights"]);
    let mean = r["mean_error_m"].as_f64().unwrap();
    assert!((0.35..=0.55).contains(&mean), "{r}");
}
