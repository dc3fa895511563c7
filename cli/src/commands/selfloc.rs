//! `swarmloc selfloc`: anchors localised from their own ranging samples (weighted SMACOF).

use crate::table::{fmt_m, table};
use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Instant;
use swarmloc::io::write_atomic;
use swarmloc::model::format::{to_jsonl, Record};

#[derive(Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct SelflocCmd {
    #[command(subcommand)]
    pub sub: Option<SelflocSub>,
    #[command(flatten)]
    pub args: Option<SelflocArgs>,
}

#[derive(Subcommand, Debug)]
pub enum SelflocSub {
    /// Propose which anchors to survey: boundary, well connected, clean links.
    Suggest {
        #[arg(long)]
        samples: PathBuf,
        #[arg(long, default_value_t = 4)]
        count: usize,
        #[arg(long, default_value_t = 3)]
        min_samples: usize,
    },
}

#[derive(Args, Debug)]
pub struct SelflocArgs {
    /// Ranging samples: selfloc TSV (`node anchor dist [error]`) or an interchange log.
    #[arg(long)]
    pub samples: PathBuf,
    /// Deployment TSV (`node x y z`) or interchange truth/anchor records: positions of the
    /// `--known` ids, heights, and the truth for the per-anchor error table.
    #[arg(long)]
    pub deployment: Option<PathBuf>,
    /// `ID,ID,…` (positions from --deployment) or `ID=x,y,z`; repeatable.
    #[arg(long, num_args = 1..)]
    pub known: Vec<String>,
    /// Every anchor's height is known (from --deployment): solve in 2D on projected ranges.
    #[arg(long)]
    pub known_heights: bool,
    #[arg(long, default_value_t = 2)]
    pub dims: usize,
    #[arg(long)]
    pub output: PathBuf,
    #[arg(long, default_value_t = 3)]
    pub min_samples: usize,
    #[arg(long, default_value_t = 128)]
    pub starts: usize,
    /// Robust reweighting passes (0 = the paper's plain SMACOF).
    #[arg(long, default_value_t = 8)]
    pub robust_passes: usize,
    /// The paper's uniform link weights instead of count/spread weights.
    #[arg(long)]
    pub uniform_weights: bool,
    /// Print the per-link report (samples, median, spread, residual, weight).
    #[arg(long)]
    pub links: bool,
    #[arg(long)]
    pub json: bool,
}

/// A selfloc input file, read once: a TSV, or an interchange log (JSON Lines).
enum TsvOrLog {
    Tsv(String),
    Log(swarmloc::io::LoadedLog),
}

fn read_tsv_or_log(path: &Path) -> Result<TsvOrLog> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let name = path.display().to_string();
    if bytes.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'{') {
        return Ok(TsvOrLog::Log(swarmloc::io::parse_log(&name, &bytes, false)?));
    }
    Ok(TsvOrLog::Tsv(String::from_utf8(bytes).with_context(|| format!("{name}: not UTF-8 text"))?))
}

fn read_samples(path: &Path) -> Result<Vec<swarmloc::selfloc::Sample>> {
    Ok(match read_tsv_or_log(path)? {
        TsvOrLog::Tsv(text) => swarmloc::selfloc::parse_samples(&path.display().to_string(), &text)?,
        // an interchange log: its range records are the samples
        TsvOrLog::Log(log) => log
            .records
            .into_iter()
            .filter_map(|r| match r {
                Record::Range(r) => Some(swarmloc::selfloc::Sample { a: r.from, b: r.to, dist_m: r.range_m }),
                _ => None,
            })
            .collect(),
    })
}

fn cmd_selfloc(a: SelflocArgs) -> Result<()> {
    use std::collections::BTreeMap;
    use swarmloc::model::geometry::Vec3;
    let t0 = Instant::now();
    let samples = read_samples(&a.samples)?;
    let deployment: Option<BTreeMap<String, Vec3>> = match &a.deployment {
        Some(p) => Some(match read_tsv_or_log(p)? {
            TsvOrLog::Tsv(text) => swarmloc::selfloc::parse_deployment(&p.display().to_string(), &text)?,
            // interchange truth (or anchor) records
            TsvOrLog::Log(log) => log
                .records
                .into_iter()
                .filter_map(|r| match r {
                    Record::Truth(t) => Some((t.id, Vec3::new(t.x, t.y, t.z))),
                    Record::Anchor(a) => Some((a.id, Vec3::new(a.x, a.y, a.z))),
                    _ => None,
                })
                .collect(),
        }),
        None => None,
    };
    let mut known = BTreeMap::new();
    for item in &a.known {
        if let Some((id, xyz)) = item.split_once('=') {
            let v: Vec<f64> = xyz
                .split(',')
                .map(|c| c.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .with_context(|| format!("--known {item}: expected ID=x,y,z"))?;
            if v.len() != 3 || v.iter().any(|c| !c.is_finite()) {
                bail!("--known {item}: expected ID=x,y,z");
            }
            known.insert(id.to_string(), Vec3::new(v[0], v[1], v[2]));
        } else {
            let dep = deployment
                .as_ref()
                .with_context(|| format!("--known {item}: ids need --deployment for their positions"))?;
            for id in item.split(',').map(str::trim).filter(|s| !s.is_empty()) {
                let p = dep.get(id).with_context(|| format!("--known {id}: not in the deployment file"))?;
                known.insert(id.to_string(), *p);
            }
        }
    }
    if a.dims != 2 && a.dims != 3 {
        bail!("--dims must be 2 or 3");
    }
    if a.known_heights && deployment.is_none() {
        bail!("--known-heights needs --deployment (the heights come from it)");
    }
    let cfg = swarmloc::selfloc::SelflocConfig {
        dims: a.dims,
        min_samples: a.min_samples,
        robust_passes: a.robust_passes,
        spread_weighting: !a.uniform_weights,
        smacof: swarmloc::solve::mds::SmacofConfig {
            starts: a.starts,
            ..swarmloc::selfloc::SelflocConfig::default().smacof
        },
        ..Default::default()
    };
    let (links, dropped) = swarmloc::selfloc::aggregate(&samples, cfg.min_samples);
    let heights = if a.known_heights { deployment.as_ref() } else { None };
    let res = swarmloc::selfloc::solve(&links, &known, heights, &cfg)?;
    let solve_ms = t0.elapsed().as_secs_f64() * 1e3;
    let recs: Vec<Record> = res
        .ids
        .iter()
        .zip(&res.positions)
        .zip(&res.known)
        .map(|((id, p), &k)| {
            Record::Anchor(swarmloc::model::format::AnchorRecord {
                id: id.clone(),
                x: p.x,
                y: p.y,
                z: p.z,
                std_m: k.then_some(0.0),
            })
        })
        .collect();
    write_atomic(&a.output, &to_jsonl(&recs))?;
    // per-anchor error against the deployment (2D error when solving in 2D)
    let mut errs: Vec<(String, f64)> = Vec::new();
    if let Some(dep) = &deployment {
        for ((id, p), &k) in res.ids.iter().zip(&res.positions).zip(&res.known) {
            if let (Some(t), false) = (dep.get(id), k) {
                let d = p - t;
                errs.push((id.clone(), if a.dims == 2 { d.xy().norm() } else { d.norm() }));
            }
        }
    }
    let e: Vec<f64> = errs.iter().map(|e| e.1).collect();
    let mean = e.iter().sum::<f64>() / e.len().max(1) as f64;
    let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / e.len().max(1) as f64).sqrt();
    let mut sorted = e.clone();
    sorted.sort_by(f64::total_cmp);
    let p90 = swarmloc::analysis::eval::percentile(&sorted, 0.9);
    let max = sorted.last().copied().unwrap_or(f64::NAN);
    let distrusted: Vec<&swarmloc::selfloc::LinkResidual> = res.residuals.iter().filter(|r| r.distrusted).collect();
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "anchors": res.ids.len(), "known": known.len(), "links": links.len(), "links_dropped": dropped,
                "samples": samples.len(), "stress": res.stress, "mean_error_m": if e.is_empty() { None } else { Some(mean) },
                "std_error_m": if e.is_empty() { None } else { Some(sd) }, "p90_error_m": if e.is_empty() { None } else { Some(p90) },
                "max_error_m": if e.is_empty() { None } else { Some(max) }, "distrusted_links": distrusted.len(), "time_ms": solve_ms,
                "per_link": links.iter().zip(&res.residuals).map(|(l, r)| serde_json::json!({
                    "a": l.a, "b": l.b, "samples": l.samples, "median_m": l.dist_m, "mad_m": l.mad_m,
                    "residual_m": r.residual_m, "weight": r.weight, "distrusted": r.distrusted })).collect::<Vec<_>>(),
            })
        );
        return Ok(());
    }
    println!(
        "{} samples -> {} links ({} dropped with < {} samples); {} anchors, {} known; {}D; {} starts; stress {:.3}; {:.1} ms",
        samples.len(),
        links.len(),
        dropped,
        cfg.min_samples,
        res.ids.len(),
        known.len(),
        a.dims,
        a.starts,
        res.stress,
        solve_ms
    );
    if a.links {
        let rows: Vec<Vec<String>> = links
            .iter()
            .zip(&res.residuals)
            .map(|(l, r)| {
                vec![
                    format!("{}-{}", l.a, l.b),
                    l.samples.to_string(),
                    fmt_m(l.dist_m),
                    fmt_m(l.mad_m),
                    format!("{:+.3}", r.residual_m),
                    format!("{:.2}", r.weight),
                    if r.distrusted { "distrusted".into() } else { String::new() },
                ]
            })
            .collect();
        print!("{}", table(&["link", "samples", "median m", "MAD m", "residual m", "weight", ""], &rows));
    }
    if !errs.is_empty() {
        let rows: Vec<Vec<String>> = errs.iter().map(|(id, v)| vec![id.clone(), fmt_m(*v)]).collect();
        print!("{}", table(&["anchor", "error m"], &rows));
        println!(
            "mean {:.3} m, std {:.3} m, p90 {:.3} m, max {:.3} m over {} estimated anchors",
            mean,
            sd,
            p90,
            max,
            e.len()
        );
    }
    if distrusted.is_empty() {
        println!("no link distrusted (all residuals within 3 robust scales)");
    } else {
        println!("distrusted links (residual beyond 3 robust scales; NLOS suspects):");
        for r in distrusted {
            println!("  {}-{}: residual {:+.3} m, weight {:.2}", r.a, r.b, r.residual_m, r.weight);
        }
    }
    println!("anchors -> {}", a.output.display());
    Ok(())
}

fn cmd_selfloc_suggest(samples: &Path, count: usize, min_samples: usize) -> Result<()> {
    let s = read_samples(samples)?;
    let (links, _) = swarmloc::selfloc::aggregate(&s, min_samples);
    let picks = swarmloc::selfloc::suggest(&links, count, &swarmloc::selfloc::SelflocConfig::default())?;
    println!("survey these {} anchors (on the boundary, well connected, clean links):", picks.len());
    let rows: Vec<Vec<String>> = picks.iter().map(|(id, sc)| vec![id.clone(), format!("{sc:.2}")]).collect();
    print!("{}", table(&["anchor", "score"], &rows));
    Ok(())
}

pub fn run(c: SelflocCmd) -> Result<()> {
    match (c.sub, c.args) {
        (Some(SelflocSub::Suggest { samples, count, min_samples }), _) => {
            cmd_selfloc_suggest(&samples, count, min_samples)
        }
        (None, Some(a)) => cmd_selfloc(a),
        (None, None) => bail!("selfloc needs --samples and --output (or the `suggest` subcommand)"),
    }
}
