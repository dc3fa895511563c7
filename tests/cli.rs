//! End-to-end tests of the `swarmloc` binary on small simulated scenarios (fixed seeds).

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_swarmloc"))
}

/// A scratch directory for one test, removed when the test ends (pass or fail).
struct Scratch(PathBuf);

impl std::ops::Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn tmpdir(name: &str) -> Scratch {
    let d = std::env::temp_dir().join(format!("swarmloc-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    Scratch(d)
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().expect("spawn swarmloc");
    assert!(
        out.status.success(),
        "{:?} failed:\n{}\n{}",
        cmd,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn sim(dir: &Path, preset: &str, seed: u64, extra: &[&str]) -> (PathBuf, PathBuf) {
    let (m, t) = (dir.join("meas.jsonl"), dir.join("truth.jsonl"));
    run(bin()
        .args(["sim", "--preset", preset, "--seed", &seed.to_string(), "--out"])
        .arg(&m)
        .arg("--truth")
        .arg(&t)
        .args(extra));
    (m, t)
}

fn solve_eval(dir: &Path, m: &Path, t: &Path, flags: &[&str]) -> serde_json::Value {
    let p = dir.join("poses.jsonl");
    run(bin().args(["solve", "--input"]).arg(m).arg("--output").arg(&p).args(flags));
    let out = run(bin().args(["eval", "--json", "--truth"]).arg(t).arg("--poses").arg(&p));
    serde_json::from_slice(&out.stdout).expect("eval --json prints one JSON object")
}

#[test]
fn room_is_localized_accurately_with_both_methods() {
    let d = tmpdir("room");
    let (m, t) = sim(&d, "room", 1, &[]);
    let e = solve_eval(&d, &m, &t, &[]);
    for k in ["nodes", "missing", "median_3d_m", "p90_3d_m", "max_3d_m", "median_2d_m", "median_yaw_deg"] {
        assert!(e.get(k).is_some(), "eval --json lacks {k}: {e}");
    }
    assert_eq!(e["missing"], 0);
    assert!(e["median_3d_m"].as_f64().unwrap() < 0.3, "{e}");
    assert!(e["median_yaw_deg"].as_f64().unwrap() < 5.0, "{e}");
    // the map of the errors, and a bad place for it named
    let map = d.join("map.svg");
    run(bin().args(["eval", "--truth"]).arg(&t).arg("--poses").arg(d.join("poses.jsonl")).arg("--plot").arg(&map));
    let svg = std::fs::read_to_string(&map).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("poses.jsonl: 6 nodes"), "{}", &svg[..svg.len().min(400)]);
    let out = bin()
        .args(["eval", "--truth"])
        .arg(&t)
        .arg("--poses")
        .arg(d.join("poses.jsonl"))
        .arg("--plot")
        .arg(d.join("no-such-dir").join("map.svg"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("no-such-dir"), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains("median 3D m"), "the table is printed all the same");
    let r = solve_eval(&d, &m, &t, &["--range-only"]);
    assert!(r["median_3d_m"].as_f64().unwrap() < 0.5, "{r}");
}

/// `solve --init`: started from the truth, the building's solve ends where the cold one does
/// (the remaining error is the objective's, not the search's); a file without poses is an error.
#[test]
fn a_solve_started_from_the_truth_finds_the_cold_solves_optimum() {
    let d = tmpdir("init");
    let (m, t) = sim(&d, "building", 3, &[]);
    let cold = solve_eval(&d, &m, &t, &[]);
    let warm = solve_eval(&d, &m, &t, &["--init", t.to_str().unwrap()]);
    assert_eq!(warm["missing"], 0);
    let (c, w) = (cold["median_3d_m"].as_f64().unwrap(), warm["median_3d_m"].as_f64().unwrap());
    assert!((c - w).abs() < 0.1 * w, "cold {cold} from the truth {warm}");
    let out =
        bin().args(["solve", "--input"]).arg(&m).arg("--output").arg(d.join("p.jsonl")).arg("--init").arg(&m).output();
    let out = out.expect("spawn swarmloc");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("no pose or truth records"), "{out:?}");
}

/// `eval --per-node | head`: a reader that stops early is the normal end of a pipe, never a
/// panic (the process ends as one killed by SIGPIPE would, quietly).
#[test]
fn a_closed_stdout_ends_the_listing_quietly() {
    use std::io::{Read, Write};
    let d = tmpdir("pipe");
    let (t, p) = (d.join("truth.jsonl"), d.join("poses.jsonl"));
    let (mut truth, mut poses) = (String::new(), String::new());
    for i in 0..5000 {
        let (x, y) = ((i % 100) as f64, (i / 100) as f64);
        truth.push_str(&format!(
            "{{\"id\":\"n{i}\",\"x\":{x},\"y\":{y},\"z\":0.0,\"roll_rad\":0.0,\"pitch_rad\":0.0,\"yaw_rad\":0.0,\"anchor\":false}}\n"
        ));
        poses.push_str(&format!(
            "{{\"type\":\"pose\",\"t\":0.0,\"id\":\"n{i}\",\"x\":{x},\"y\":{},\"z\":0.0,\"subgraph\":\"g0\",\"anchored\":false}}\n",
            y + 0.01 * (i % 7) as f64
        ));
    }
    std::fs::File::create(&t).and_then(|mut f| f.write_all(truth.as_bytes())).expect("truth");
    std::fs::File::create(&p).and_then(|mut f| f.write_all(poses.as_bytes())).expect("poses");
    let mut child = bin()
        .args(["eval", "--per-node", "--truth"])
        .arg(&t)
        .arg("--poses")
        .arg(&p)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn swarmloc");
    let mut first = [0u8; 64];
    child.stdout.take().expect("stdout").read_exact(&mut first).expect("the listing starts");
    let out = child.wait_with_output().expect("wait");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(out.status.code(), Some(141), "{stderr}");
}

#[test]
fn field50_los_beats_range_only() {
    let d = tmpdir("field50");
    let (m, t) = sim(&d, "field50", 2, &["--los-only"]);
    let e = solve_eval(&d, &m, &t, &["--robust", "pseudo-huber"]);
    let r = solve_eval(&d, &m, &t, &["--range-only"]);
    assert_eq!(e["missing"], 0);
    assert!(e["median_3d_m"].as_f64().unwrap() < 1.0, "{e}");
    assert!(e["median_3d_m"].as_f64().unwrap() < r["median_3d_m"].as_f64().unwrap(), "locate3d {e} vs range-only {r}");
}

#[test]
fn bad_input_is_an_error_with_file_line_field_and_exit_code_2() {
    let d = tmpdir("bad");
    let (m, _) = sim(&d, "room", 3, &[]);
    let mut text = std::fs::read_to_string(&m).unwrap();
    text.push_str("{\"type\":\"range\",\"t\":0,\"from\":\"n0\",\"to\":\"n1\",\"range_m\":-2}\n");
    text.push_str("not json\n");
    let bad = d.join("bad.jsonl");
    std::fs::write(&bad, &text).unwrap();
    let lines = text.lines().count();
    let p = d.join("poses.jsonl");
    let out = bin().args(["solve", "--input"]).arg(&bad).arg("--output").arg(&p).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains(&format!("bad.jsonl:{}: field 'range_m': must be > 0", lines - 1)), "{err}");
    assert!(err.contains(&format!("bad.jsonl:{lines}: malformed JSON")), "{err}");
    assert!(!p.exists(), "nothing partial is written");
    // --skip-bad keeps the good lines and counts the bad ones by reason
    let out = run(bin().args(["solve", "--skip-bad", "--input"]).arg(&bad).arg("--output").arg(&p));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("skipped 2 bad lines") && err.contains("1 malformed json") && err.contains("1 non-positive value"),
        "{err}"
    );
    assert!(p.exists());
}

#[test]
fn garbage_bytes_never_panic() {
    let d = tmpdir("garbage");
    let g = d.join("g.jsonl");
    let bytes: Vec<u8> = (0..4000u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect();
    std::fs::write(&g, bytes).unwrap();
    for skip in [false, true] {
        let mut c = bin();
        c.args(["solve", "--input"]).arg(&g).arg("--output").arg(d.join("p.jsonl"));
        if skip {
            c.arg("--skip-bad");
        }
        let out = c.output().unwrap();
        let code = out.status.code();
        assert!(code == Some(2) || code == Some(0), "exit {code:?}: {}", String::from_utf8_lossy(&out.stderr));
        assert!(!String::from_utf8_lossy(&out.stderr).contains("panicked"));
    }
}

#[test]
fn unknown_preset_and_missing_file_are_clear_errors() {
    let d = tmpdir("errors");
    let out = bin()
        .args(["sim", "--preset", "moon", "--out"])
        .arg(d.join("m"))
        .arg("--truth")
        .arg(d.join("t"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown preset 'moon'"));
    let out =
        bin().args(["solve", "--input"]).arg(d.join("absent.jsonl")).arg("--output").arg(d.join("p")).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("absent.jsonl"));
    assert_eq!(err.matches("(os error 2)").count(), 1, "the cause once: {err}");
}

#[test]
fn crlb_bounds_the_error_on_a_los_scenario() {
    let d = tmpdir("crlb");
    let (m, t) = sim(&d, "room", 5, &["--los-only", "--nodes", "10"]);
    let out = run(bin().args(["crlb", "--json", "--input"]).arg(&m).arg("--truth").arg(&t));
    let c: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let bound = c["rmse_bound_m"].as_f64().unwrap();
    assert!(bound > 0.0 && bound < 0.2, "{c}");
    let e = solve_eval(&d, &m, &t, &["--robust", "none"]);
    let rmse = e["rmse_3d_m"].as_f64().unwrap();
    assert!(rmse >= 0.5 * bound, "an estimate cannot beat the bound by much on one draw: {rmse} vs {bound}");
    assert!(rmse < 4.0 * bound, "{rmse} vs bound {bound}");
}

/// `demo` prints both methods on one log and, beneath, the log's Cramér–Rao bound with its yaw
/// bound; the Locate3D row sits within a few times the bound, range-only far above it.
#[test]
fn demo_prints_both_methods_and_the_bound() {
    let d = tmpdir("demo");
    let out = run(bin().args(["demo", "--preset", "room", "--seed", "2", "--plot"]).arg(d.join("room.svg")));
    let text = String::from_utf8_lossy(&out.stdout);
    let row = |name: &str| -> Vec<String> {
        let line = text.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("no {name} row in:\n{text}"));
        line.split_whitespace().map(String::from).collect()
    };
    let (joint, range_only) = (row("locate3d"), row("range-only"));
    let bound_line = text.lines().find(|l| l.starts_with("Cramér–Rao bound")).expect("a bound line");
    let number_after = |key: &str| -> f64 {
        let at = bound_line.find(key).unwrap_or_else(|| panic!("no '{key}' in {bound_line}")) + key.len();
        bound_line[at..]
            .trim_start()
            .split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let bound_m = number_after("median per-node");
    let yaw_deg = number_after("yaw");
    assert!(bound_m > 0.0 && bound_m < 1.0 && yaw_deg > 0.0 && yaw_deg < 10.0, "{bound_line}");
    let median = |r: &[String]| r[3].parse::<f64>().unwrap();
    assert!(median(&joint) < 5.0 * bound_m + 0.1, "locate3d {joint:?} against bound {bound_m} m");
    assert!(median(&range_only) > median(&joint), "{range_only:?} vs {joint:?}");
    // each method's map, its caption with the table's median
    for (file, r) in [("room.svg", &joint), ("room-range-only.svg", &range_only)] {
        let svg = std::fs::read_to_string(d.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"), "{file} is not an SVG document");
        let caption = format!("median {:.2} m", median(r));
        assert!(svg.contains(&caption), "{file} lacks '{caption}'");
    }
}

#[test]
fn track_prints_the_three_methods_as_json() {
    let out = run(bin().args(["track", "--preset", "uav-rectangle", "--duration-s", "12", "--json"]));
    let text = String::from_utf8_lossy(&out.stdout);
    let last: serde_json::Value = serde_json::from_str(text.lines().last().unwrap()).unwrap();
    let names: Vec<&str> = last["methods"].as_array().unwrap().iter().map(|m| m["name"].as_str().unwrap()).collect();
    assert_eq!(&names[..3], &["graph", "ekf", "multilateration"]);
    for m in last["methods"].as_array().unwrap() {
        for k in ["mean_abs_x_m", "mean_abs_y_m", "mean_abs_z_m", "p75_3d_m"] {
            assert!(m[k].as_f64().unwrap() > 0.0, "{m}");
        }
    }
}

#[test]
fn calibrate_fits_the_line_and_reports_bad_rows() {
    let d = tmpdir("calib");
    let f = d.join("cal.tsv");
    let mut text = String::from("range\tdistance\n");
    for i in 1..30 {
        let r = i as f64 * 0.3;
        text.push_str(&format!("{r}\t{}\n", 1.01 * r - 0.03));
    }
    std::fs::write(&f, &text).unwrap();
    let out = run(bin().args(["calibrate", "--json", "--samples"]).arg(&f));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!((v["a"].as_f64().unwrap() - 1.01).abs() < 1e-9 && (v["b"].as_f64().unwrap() + 0.03).abs() < 1e-9, "{v}");
    text.push_str("2.0\tfar\n");
    std::fs::write(&f, &text).unwrap();
    let out = bin().args(["calibrate", "--samples"]).arg(&f).output().unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("cal.tsv:31: column 'distance'"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn selfloc_names_a_bad_tsv_row_and_solves_an_interchange_log() {
    let d = tmpdir("selfloc");
    let f = d.join("rng.tsv");
    std::fs::write(&f, "node\tanchor\tdist\n1\t2\t5.0\n1\t3\t-4\n").unwrap();
    let out = bin()
        .args(["selfloc", "--samples"])
        .arg(&f)
        .args(["--known", "1=0,0,0", "--known", "2=5,0,0", "--output"])
        .arg(d.join("a.jsonl"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("rng.tsv:3: column 'dist': must be > 0"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // a simulated room as an interchange log: its range records are the samples
    let (m, t) = sim(&d, "room", 2, &["--los-only"]);
    let truth = std::fs::read_to_string(&t).unwrap();
    let known: Vec<String> = truth
        .lines()
        .take(3)
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            format!("{}={},{},{}", v["id"].as_str().unwrap(), v["x"], v["y"], v["z"])
        })
        .collect();
    let out_file = d.join("anchors.jsonl");
    let mut c = bin();
    c.args(["selfloc", "--dims", "3", "--min-samples", "1", "--samples"]).arg(&m).arg("--output").arg(&out_file);
    for k in &known {
        c.args(["--known", k]);
    }
    run(&mut c);
    assert_eq!(std::fs::read_to_string(&out_file).unwrap().lines().count(), 6);
}

/// Every shipped config file loads: the solver config equals the built-in defaults (so the
/// file documents them truthfully), and the presets and runtime configs parse.
#[test]
fn shipped_configs_load() {
    // the workspace root (these tests belong to the command line's package, cli/)
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let text = std::fs::read_to_string(root.join("configs/solver.toml")).unwrap();
    let cfg: swarmloc::solve::SolverConfig = toml::from_str(&text).unwrap();
    assert_eq!(cfg, swarmloc::solve::SolverConfig::default(), "configs/solver.toml drifted from the defaults");
    for (name, _) in swarmloc::sim::PRESETS {
        swarmloc::sim::SimConfig::preset(name).unwrap();
    }
    let d = tmpdir("configs");
    let (m, _) = sim(&d, "room", 1, &[]);
    run(bin()
        .args(["solve", "--config"])
        .arg(root.join("configs/solver.toml"))
        .arg("--input")
        .arg(&m)
        .arg("--output")
        .arg(d.join("p.jsonl")));
    let read = |f: &str| std::fs::read_to_string(root.join("configs").join(f)).unwrap();
    let leader: swarmloc_leader::LeaderConfig = toml::from_str(&read("leader.toml")).unwrap();
    assert_eq!(leader, Default::default(), "configs/leader.toml drifted from the defaults");
    let agent: swarmloc_agent::AgentConfig = toml::from_str(&read("agent.toml")).unwrap();
    assert_eq!(agent, Default::default(), "configs/agent.toml drifted from the defaults");
    for f in ["zenoh-client.json5", "zenoh-tls.json5"] {
        swarmloc::transport::zenoh::check_config_file(&root.join("configs").join(f)).unwrap_or_else(|e| panic!("{e}"));
    }
}

#[test]
fn track_online_streams_one_pose_per_range() {
    let d = tmpdir("track-online");
    let (log, truth) = (d.join("log.jsonl"), d.join("truth.jsonl"));
    run(bin()
        .args(["track", "--preset", "uav-rectangle", "--duration-s", "8", "--json", "--write-log"])
        .arg(&log)
        .arg("--write-truth")
        .arg(&truth));
    let out = run(bin().args(["track", "--input"]).arg(&log));
    let poses: Vec<serde_json::Value> =
        String::from_utf8_lossy(&out.stdout).lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let truth: Vec<serde_json::Value> =
        std::fs::read_to_string(&truth).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(poses.len(), truth.len(), "one pose per range");
    let err: Vec<f64> = poses
        .iter()
        .zip(&truth)
        .filter(|(p, _)| p["t"].as_f64().unwrap() >= 2.0)
        .map(|(p, t)| {
            ["x", "y", "z"]
                .iter()
                .map(|k| (p[*k].as_f64().unwrap() - t[*k].as_f64().unwrap()).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .collect();
    let mean = err.iter().sum::<f64>() / err.len() as f64;
    assert!(mean < 0.15, "mean online 3D error {mean}");
    // without anchors nothing can be tracked: a clear error, not silence
    let no_anchors = d.join("no-anchors.jsonl");
    let text: String = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter(|l| !l.contains("anchor"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&no_anchors, text).unwrap();
    let out = bin().args(["track", "--input"]).arg(&no_anchors).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("none between a tag and a known anchor"));
}

#[test]
fn bench_scale_runs_with_a_solver_config_of_its_own() {
    let d = tmpdir("scale-config");
    let scale_run = |config: Option<&Path>| {
        let mut cmd = bin();
        cmd.args(["bench", "scale-run", "--nodes", "300", "--anchors", "15"]);
        if let Some(c) = config {
            cmd.arg("--config").arg(c);
        }
        let out = run(&mut cmd);
        let line = String::from_utf8_lossy(&out.stdout).lines().last().unwrap_or_default().to_string();
        let v: serde_json::Value = serde_json::from_str(&line).unwrap();
        v["median_error_m"].as_f64().unwrap()
    };
    // without refinement the start's error stays: the config reaches the solve
    let start_only = d.join("start-only.toml");
    std::fs::write(&start_only, "[large]\niterations = 0\n").unwrap();
    let refined = scale_run(None);
    let unrefined = scale_run(Some(&start_only));
    assert!(refined < 1.0, "default: median {refined} m");
    assert!(unrefined > 3.0 * refined, "iterations = 0: median {unrefined} m against {refined} m");
    // a bad file is named, before any run
    let bad = d.join("bad.toml");
    std::fs::write(&bad, "[large]\niterattions = 3\n").unwrap();
    let out = bin().args(["bench", "scale", "--sizes", "300", "--config"]).arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("bad.toml") && err.contains("iterattions"), "{err}");
    assert!(!err.contains("bench scale: 300 nodes"), "a run started: {err}");
    // a wall budget the stages before the solve already spend: the start's map, reported
    // as stopped by the budget before any iteration
    let out = run(bin().args(["bench", "scale-run", "--nodes", "300", "--anchors", "15", "--budget-s", "0"]));
    let line = String::from_utf8_lossy(&out.stdout).lines().last().unwrap_or_default().to_string();
    let v: serde_json::Value = serde_json::from_str(&line).unwrap();
    assert_eq!(v["method"], "locate3d-budget", "{v}");
    assert_eq!(v["refinement"], "time_budget", "{v}");
    assert_eq!(v["lm_iterations"], 0, "{v}");
    assert_eq!(v["wall_budget_s"], 0.0, "{v}");
    let budgeted = v["median_error_m"].as_f64().unwrap();
    assert!(budgeted > 3.0 * refined, "budget 0: median {budgeted} m against {refined} m");
}
