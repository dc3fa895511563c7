//! Anchor self-localisation (Corbalán et al., "Self-Localization of Ultra-Wideband Anchors:
//! From Theory to Practice").
//!
//! 1. **Aggregation**: all samples of a link, both directions merged, become one distance, the
//!    median (as the paper); links with fewer than `min_samples` are dropped. Spread is reported
//!    as the median absolute deviation (MAD).
//! 2. **Solve**: weighted SMACOF ([`crate::solve::mds`], shared with the core's range-only mode) with
//!    the surveyed anchors held fixed and many random starts in parallel; the lowest stress
//!    wins. In 2D with known heights each slant distance is projected, `δₕ = √(δ² − Δz²)`.
//!    Beyond the paper, links are weighted `n / (MAD² + σ₀²)` by their sample count and spread
//!    (`--uniform-weights` restores the paper's uniform weights).
//! 3. **Robust reweighting** (beyond the paper): iteratively reweighted SMACOF, warm-started
//!    from the best start, with Huber weights on residuals scaled by a robust (MAD) scale, so
//!    NLOS-corrupted links lose their pull. Links whose final residual exceeds 3 robust scales
//!    are reported as distrusted.

use crate::model::geometry::Vec3;
use crate::model::robust::RobustKernel;
use crate::solve::mds::{smacof, SmacofConfig, StressEdge, StressProblem};
use std::collections::{BTreeMap, HashMap};

/// One ranging sample between two anchors.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    pub a: String,
    pub b: String,
    pub dist_m: f64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("{file}:{line}: column '{column}': {reason}")]
pub struct TsvError {
    pub file: String,
    pub line: usize,
    pub column: String,
    pub reason: String,
}

/// Parses a tab-separated file with a header naming (at least) `columns`; returns one map of
/// the requested columns per data row.
pub fn parse_tsv(file: &str, text: &str, columns: &[&str]) -> Result<Vec<(usize, Vec<String>)>, TsvError> {
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty());
    let err =
        |line: usize, column: &str, reason: String| TsvError { file: file.into(), line, column: column.into(), reason };
    let (_, header) = lines.next().ok_or_else(|| err(1, columns[0], "empty file, expected a header".into()))?;
    let names: Vec<&str> = header.split('\t').map(str::trim).collect();
    let idx: Vec<usize> = columns
        .iter()
        .map(|c| {
            names.iter().position(|n| n == c).ok_or_else(|| err(1, c, format!("missing from the header {names:?}")))
        })
        .collect::<Result<_, _>>()?;
    let mut rows = Vec::new();
    for (i, l) in lines {
        let cells: Vec<&str> = l.split('\t').map(str::trim).collect();
        let mut row = Vec::with_capacity(idx.len());
        for (c, &k) in columns.iter().zip(&idx) {
            let v = cells.get(k).filter(|v| !v.is_empty()).ok_or_else(|| err(i + 1, c, "missing value".into()))?;
            row.push((*v).to_string());
        }
        rows.push((i + 1, row));
    }
    Ok(rows)
}

fn number(file: &str, line: usize, column: &str, v: &str) -> Result<f64, TsvError> {
    match v.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(TsvError {
            file: file.into(),
            line,
            column: column.into(),
            reason: format!("not a finite number: {v:?}"),
        }),
    }
}

/// Ranging samples in the selfloc TSV layout (`node anchor dist [error]`).
pub fn parse_samples(file: &str, text: &str) -> Result<Vec<Sample>, TsvError> {
    let mut out = Vec::new();
    for (line, row) in parse_tsv(file, text, &["node", "anchor", "dist"])? {
        let dist_m = number(file, line, "dist", &row[2])?;
        if dist_m <= 0.0 {
            return Err(TsvError {
                file: file.into(),
                line,
                column: "dist".into(),
                reason: format!("must be > 0 (got {dist_m})"),
            });
        }
        if row[0] == row[1] {
            return Err(TsvError { file: file.into(), line, column: "anchor".into(), reason: "equals node".into() });
        }
        out.push(Sample { a: row[0].clone(), b: row[1].clone(), dist_m });
    }
    Ok(out)
}

/// Deployment positions (`node x y z [addr]`).
pub fn parse_deployment(file: &str, text: &str) -> Result<BTreeMap<String, Vec3>, TsvError> {
    let mut out = BTreeMap::new();
    for (line, row) in parse_tsv(file, text, &["node", "x", "y", "z"])? {
        let p = Vec3::new(
            number(file, line, "x", &row[1])?,
            number(file, line, "y", &row[2])?,
            number(file, line, "z", &row[3])?,
        );
        out.insert(row[0].clone(), p);
    }
    Ok(out)
}

/// One aggregated link.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Link {
    pub a: String,
    pub b: String,
    pub samples: usize,
    pub dist_m: f64,
    pub mad_m: f64,
}

/// Merges both directions of every link; the median of its samples; drops thin links.
pub fn aggregate(samples: &[Sample], min_samples: usize) -> (Vec<Link>, usize) {
    let mut by: BTreeMap<(String, String), Vec<f64>> = BTreeMap::new();
    for s in samples {
        let key = if s.a <= s.b { (s.a.clone(), s.b.clone()) } else { (s.b.clone(), s.a.clone()) };
        by.entry(key).or_default().push(s.dist_m);
    }
    let mut dropped = 0;
    let mut links = Vec::new();
    for ((a, b), v) in by {
        if v.len() < min_samples {
            dropped += 1;
            continue;
        }
        let med = crate::analysis::eval::median(&v);
        let mad = crate::analysis::eval::median(&v.iter().map(|x| (x - med).abs()).collect::<Vec<_>>());
        links.push(Link { a, b, samples: v.len(), dist_m: med, mad_m: mad });
    }
    (links, dropped)
}

#[derive(Clone, Debug, serde::Serialize, serde::Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SelflocConfig {
    pub dims: usize,
    pub min_samples: usize,
    pub smacof: SmacofConfig,
    /// Robust reweighting passes after the random starts (0 = the paper's plain SMACOF).
    pub robust_passes: usize,
    /// Huber threshold in robust scales.
    pub robust_delta: f64,
    /// Weight links by their sample count and spread, `n / (MAD² + σ₀²)`, instead of uniformly.
    pub spread_weighting: bool,
    /// σ₀: a floor for the spread (a typical DS-TWR ranging σ), so a link whose few samples
    /// agree by chance does not dominate.
    pub spread_floor_m: f64,
}

impl Default for SelflocConfig {
    fn default() -> Self {
        Self {
            dims: 2,
            min_samples: 3,
            smacof: SmacofConfig { starts: 128, max_iterations: 300, tolerance: 1e-6, seed: 1 },
            robust_passes: 8,
            robust_delta: 1.5,
            spread_weighting: true,
            spread_floor_m: 0.1,
        }
    }
}

#[derive(Clone, Debug, serde::Serialize)]
pub struct LinkResidual {
    pub a: String,
    pub b: String,
    pub residual_m: f64,
    pub weight: f64,
    pub distrusted: bool,
}

#[derive(Clone, Debug)]
pub struct SelflocResult {
    pub ids: Vec<String>,
    pub positions: Vec<Vec3>,
    pub known: Vec<bool>,
    pub stress: f64,
    pub residuals: Vec<LinkResidual>,
}

#[derive(Debug, thiserror::Error)]
pub enum SelflocError {
    #[error("need at least {need} known anchors for a {dims}D solve, got {got}")]
    TooFewKnown { need: usize, got: usize, dims: usize },
    #[error("known anchor '{0}' has no kept ranging link (a link needs at least --min-samples samples)")]
    KnownWithoutLinks(String),
    #[error("--known-heights needs a height for '{0}' (from the deployment file)")]
    MissingHeight(String),
    #[error("solver failed: {0}")]
    Solver(#[from] crate::sparse::SparseError),
}

/// Solves anchor positions. `heights` (2D only) gives every anchor's z.
pub fn solve(
    links: &[Link],
    known: &BTreeMap<String, Vec3>,
    heights: Option<&BTreeMap<String, Vec3>>,
    cfg: &SelflocConfig,
) -> Result<SelflocResult, SelflocError> {
    let ids = anchor_ids(links);
    let index: HashMap<&str, usize> = ids.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect();
    for k in known.keys() {
        if !index.contains_key(k.as_str()) {
            return Err(SelflocError::KnownWithoutLinks(k.clone()));
        }
    }
    let need = if cfg.dims == 2 { 2 } else { 3 };
    if known.len() < need {
        return Err(SelflocError::TooFewKnown { need, got: known.len(), dims: cfg.dims });
    }
    let z: Option<Vec<f64>> = match (cfg.dims, heights) {
        (2, Some(h)) => Some(
            ids.iter()
                .map(|id| h.get(id).map(|p| p.z).ok_or_else(|| SelflocError::MissingHeight(id.clone())))
                .collect::<Result<_, _>>()?,
        ),
        (2, None) => Some(ids.iter().map(|id| known.get(id).map_or(0.0, |p| p.z)).collect()),
        _ => None,
    };
    let mut edges: Vec<StressEdge> = links
        .iter()
        .map(|l| {
            let (i, j) = (index[l.a.as_str()], index[l.b.as_str()]);
            let delta = match &z {
                Some(z) => (l.dist_m.powi(2) - (z[i] - z[j]).powi(2)).max(1e-6).sqrt(),
                None => l.dist_m,
            };
            StressEdge { i, j, delta, weight: link_weight(l, cfg) }
        })
        .collect();
    let base_w: Vec<f64> = edges.iter().map(|e| e.weight).collect();
    let fixed: Vec<Option<Vec3>> = ids.iter().map(|id| known.get(id).copied()).collect();
    let mut problem = StressProblem { n: ids.len(), dims: cfg.dims, edges: edges.clone(), fixed, heights: z.clone() };
    let best = smacof(&problem, &cfg.smacof, &[])?;
    let mut x = best.positions;
    let resid = |x: &[Vec3], e: &StressEdge| {
        let d = x[e.i] - x[e.j];
        (if cfg.dims == 2 { d.xy().norm() } else { d.norm() }) - e.delta
    };
    let mut scale = 1.0;
    for _ in 0..cfg.robust_passes {
        let r: Vec<f64> = edges.iter().map(|e| resid(&x, e)).collect();
        scale = (1.4826 * crate::analysis::eval::median(&r.iter().map(|v| v.abs()).collect::<Vec<_>>())).max(0.02);
        for ((e, rv), w0) in edges.iter_mut().zip(&r).zip(&base_w) {
            e.weight = w0 * RobustKernel::Huber.weight(rv.abs() / scale, cfg.robust_delta);
        }
        problem.edges = edges.clone();
        let warm = smacof(&problem, &SmacofConfig { starts: 0, ..cfg.smacof.clone() }, std::slice::from_ref(&x))?;
        x = warm.positions;
    }
    let residuals = links
        .iter()
        .zip(&edges)
        .map(|(l, e)| {
            let r = resid(&x, e);
            LinkResidual {
                a: l.a.clone(),
                b: l.b.clone(),
                residual_m: r,
                weight: e.weight,
                distrusted: r.abs() > 3.0 * scale.max(0.05),
            }
        })
        .collect();
    let stress = problem.stress(&x);
    let known_flags = ids.iter().map(|id| known.contains_key(id)).collect();
    Ok(SelflocResult { ids, positions: x, known: known_flags, stress, residuals })
}

/// Link weight: uniform (the paper) or, with `spread_weighting`, `n / (MAD² + σ₀²)`.
fn link_weight(l: &Link, cfg: &SelflocConfig) -> f64 {
    if cfg.spread_weighting {
        l.samples as f64 / (l.mad_m.powi(2) + cfg.spread_floor_m.powi(2))
    } else {
        1.0
    }
}

/// Every anchor some link reaches, in natural order (the index order of a solve).
fn anchor_ids(links: &[Link]) -> Vec<String> {
    let mut ids: Vec<String> = links.iter().flat_map(|l| [l.a.clone(), l.b.clone()]).collect();
    ids.sort_by_key(|a| natural(a));
    ids.dedup();
    ids
}

/// Orders "10" after "9": numeric ids compare as numbers.
pub fn natural(s: &str) -> (u64, String) {
    (s.parse::<u64>().unwrap_or(u64::MAX), s.to_string())
}

/// Which anchors to survey: on the boundary of the deployment, well connected, with clean
/// (low-spread, LOS-like) links — the paper's finding. Works on a relative layout (SMACOF with
/// no anchor known) when no positions are given. Returns `(id, score)` best first.
pub fn suggest(links: &[Link], count: usize, cfg: &SelflocConfig) -> Result<Vec<(String, f64)>, SelflocError> {
    let ids = anchor_ids(links);
    let index: HashMap<&str, usize> = ids.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect();
    let edges: Vec<StressEdge> = links
        .iter()
        .map(|l| StressEdge { i: index[l.a.as_str()], j: index[l.b.as_str()], delta: l.dist_m, weight: 1.0 })
        .collect();
    let p = StressProblem {
        n: ids.len(),
        dims: 2,
        edges,
        fixed: vec![None; ids.len()],
        heights: Some(vec![0.0; ids.len()]),
    };
    let rel = smacof(&p, &SmacofConfig { starts: 32, ..cfg.smacof.clone() }, &[])?.positions;
    let c = rel.iter().sum::<Vec3>() / rel.len().max(1) as f64;
    let rmax = rel.iter().map(|q| (q - c).xy().norm()).fold(0.0, f64::max).max(1e-9);
    let mut score: Vec<(usize, f64)> = (0..ids.len())
        .map(|i| {
            let mine: Vec<&Link> =
                links.iter().filter(|l| index[l.a.as_str()] == i || index[l.b.as_str()] == i).collect();
            let degree = mine.len() as f64;
            let clean = mine.iter().filter(|l| l.mad_m < 0.1).count() as f64 / degree.max(1.0);
            let boundary = (rel[i] - c).xy().norm() / rmax;
            (i, boundary * (1.0 + degree.ln_1p()) * (0.5 + clean))
        })
        .collect();
    score.sort_by(|a, b| b.1.total_cmp(&a.1));
    // greedy spread: prefer candidates far from those already chosen
    let mut chosen: Vec<(usize, f64)> = Vec::new();
    while chosen.len() < count.min(ids.len()) {
        let pick = score
            .iter()
            .filter(|(i, _)| !chosen.iter().any(|(j, _)| j == i))
            .max_by(|a, b| {
                let spread = |i: usize| {
                    chosen
                        .iter()
                        .map(|(j, _)| (rel[i] - rel[*j]).xy().norm())
                        .fold(f64::INFINITY, f64::min)
                        .min(2.0 * rmax)
                        / rmax
                };
                (a.1 * (0.5 + spread(a.0))).total_cmp(&(b.1 * (0.5 + spread(b.0))))
            })
            .copied();
        match pick {
            Some(p) => chosen.push(p),
            None => break,
        }
    }
    Ok(chosen.into_iter().map(|(i, s)| (ids[i].clone(), s)).collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aggregation_merges_directions_and_takes_the_median() {
        let s = |a: &str, b: &str, d: f64| Sample { a: a.into(), b: b.into(), dist_m: d };
        let samples = vec![s("1", "2", 5.0), s("2", "1", 5.2), s("1", "2", 9.0), s("1", "3", 4.0), s("3", "1", 4.1)];
        let (links, dropped) = aggregate(&samples, 3);
        assert_eq!(dropped, 1, "link 1-3 has two samples");
        assert_eq!(links.len(), 1);
        assert_eq!((links[0].a.as_str(), links[0].b.as_str(), links[0].samples), ("1", "2", 3));
        assert_eq!(links[0].dist_m, 5.2);
    }

    #[test]
    fn a_bad_tsv_row_is_an_error_with_its_line() {
        let text = "node\tanchor\tdist\terror\n1\t2\t5.0\t0.1\n1\t3\tfive\t0.1\n";
        let e = parse_samples("rng.tsv", text).unwrap_err();
        assert_eq!(e.to_string(), "rng.tsv:3: column 'dist': not a finite number: \"five\"");
        let e = parse_samples("rng.tsv", "node\tdist\n1\t2\n").unwrap_err();
        assert!(e.to_string().contains("column 'anchor': missing from the header"), "{e}");
        let e = parse_samples("rng.tsv", "node\tanchor\tdist\n4\t4\t1.0\n").unwrap_err();
        assert_eq!(e.line, 2);
    }

    /// Exact distances in 3D with four known anchors recover the layout.
    #[test]
    fn exact_layout_is_recovered_in_3d_and_2d() {
        let pts: Vec<(String, Vec3)> = [
            (0.0, 0.0, 1.0),
            (20.0, 0.0, 3.0),
            (0.0, 15.0, 2.0),
            (20.0, 15.0, 5.0),
            (7.0, 4.0, 2.5),
            (12.0, 9.0, 1.0),
            (5.0, 11.0, 4.0),
        ]
        .iter()
        .enumerate()
        .map(|(i, &(x, y, z))| (format!("{}", i + 1), Vec3::new(x, y, z)))
        .collect();
        let mut links = Vec::new();
        for i in 0..pts.len() {
            for j in i + 1..pts.len() {
                links.push(Link {
                    a: pts[i].0.clone(),
                    b: pts[j].0.clone(),
                    samples: 5,
                    dist_m: (pts[i].1 - pts[j].1).norm(),
                    mad_m: 0.0,
                });
            }
        }
        let known: BTreeMap<String, Vec3> = pts[..4].iter().cloned().collect();
        let all: BTreeMap<String, Vec3> = pts.iter().cloned().collect();
        for (dims, heights) in [(3, None), (2, Some(&all))] {
            let cfg = SelflocConfig { dims, ..Default::default() };
            let r = solve(&links, &known, heights, &cfg).unwrap();
            for (id, p) in &pts {
                let k = r.ids.iter().position(|s| s == id).unwrap();
                assert!((r.positions[k] - p).norm() < 1e-3, "{dims}D {id}: {:?} vs {p:?}", r.positions[k]);
            }
        }
    }
}
