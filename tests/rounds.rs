//! Measurement rounds end to end: the ablation ladder of Locate3D's Fig. 14 through the
//! `swarmloc bench ablation --json` command, and Algorithm 1's tree against random spanning
//! trees (fixed seeds; accuracy and latency-model figures, never wall-clock time).

use std::process::Command;
use swarmloc::sim::SimConfig;

#[test]
fn ablation_ladder_json_and_its_claims() {
    let out = Command::new(env!("CARGO_BIN_EXE_swarmloc"))
        .args(["bench", "ablation", "--preset", "building", "--rounds", "10", "--json"])
        .output()
        .expect("spawn swarmloc");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().expect("a JSON line");
    let v: serde_json::Value = serde_json::from_str(last).expect("JSON");
    let variants = v["variants"].as_array().expect("variants");
    let names: Vec<&str> = variants.iter().map(|x| x["name"].as_str().unwrap_or("")).collect();
    assert_eq!(names, ["range-only", "range + raw angles", "+ angle filter", "+ rigidity", "+ MST edge selection"]);
    for x in variants {
        for k in ["round_latency_ms", "edges_per_round", "median_error_m", "p90_error_m"] {
            assert!(x[k].as_f64().is_some_and(f64::is_finite), "{k} in {x}");
        }
    }
    let f = |i: usize, k: &str| variants[i][k].as_f64().unwrap_or(f64::NAN);
    // the angle filter repairs what raw angles break
    assert!(f(2, "median_error_m") < 0.5 * f(1, "median_error_m"));
    // the full system: the target of ≤ 25 % of the range-only latency (10 rounds, the cold start
    // included) at no worse a median error, every node localized every round
    assert!(f(4, "round_latency_ms") <= 0.25 * f(0, "round_latency_ms"), "{last}");
    assert_eq!(f(4, "localized_fraction"), 1.0, "{last}");
    // ...and each of its selections after the cold start planned rigid
    assert_eq!(variants[4]["rigid_selections"], serde_json::json!([9, 9]), "{last}");
    assert!(f(4, "edges_per_round") < 0.4 * f(0, "edges_per_round"));
    assert!(f(4, "median_error_m") <= 1.1 * f(0, "median_error_m"));
    assert!(f(4, "median_error_m") < 2.5);
}

#[test]
fn algorithm_one_tree_beats_random_spanning_trees() {
    let cfg = SimConfig::preset("building").expect("preset");
    let r = swarmloc::rounds::trees::tree_rank(&cfg, 100).expect("rank");
    assert_eq!(r.samples, 100);
    assert!(r.percentile <= 5.0, "{r:?}");
    assert!(r.mst_median_error_m < r.sampled_median_error_m);
}
