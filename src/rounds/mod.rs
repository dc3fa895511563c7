//! Localization as a sequence of measurement rounds.
//!
//! Round 0 is a cold start: every node measures all the neighbours it reaches. Each later
//! round measures only what the [`Strategy`] asks for — with edge selection, the minimum
//! spanning tree by area of uncertainty plus its critical edges ([`crate::rounds::selection`]) over the
//! candidates the previous estimate makes feasible — and solves warm from that estimate.
//!
//! Per round: measure → network (field-of-view filter) → prior filter (an angle is wrong when
//! the IMU attitude and the prior say the peer cannot be inside the array's field of view) →
//! rigid subgraphs ([`crate::analysis::rigidity`]) → solve → score against the truth at that time.
//! Latency: each exchange takes one slot ([`crate::rounds::schedule`]); the round's latency is the
//! length of the schedule of the exchanges it asked for.
//!
//! The prior carried to the next round is updated from the largest rigid subgraph's poses (plus
//! anchored ones): the other subgraphs live in frames of their own, and mixing frames in a warm
//! start would misplace them. A node the round did not place keeps its last estimate. With
//! [`RoundsConfig::prior_speed_mps`] the carried estimates also enter the solve, as soft position
//! priors whose spread grows with their age; they pin every subgraph to the carried frame, so
//! a selection left loose (an expected angle that did not arrive, or selections that are not
//! made rigid) still places every node.

pub mod schedule;
pub mod selection;
pub mod trees;

use crate::analysis::eval::{evaluate, percentile};
use crate::model::format::Record;
use crate::model::geometry::{angles_from_direction, Vec3};
use crate::model::network::{MeasurementDefaults, Network};
use crate::rounds::selection::{rigidify, select, Candidate, SelectionConfig};
use crate::sim::MobileWorld;
use crate::solve::{pose_records, solve, solve_with, Options, PriorPose, Quiet, SolverConfig};
use serde::Serialize;
use std::collections::HashMap;

/// What a run does each round.
#[derive(Clone, Debug)]
pub struct Strategy {
    pub name: String,
    pub solver: SolverConfig,
    /// Drop angles the prior says cannot be inside the field of view.
    pub prior_filter: bool,
    /// After round 0, measure only the selected edges.
    pub select: bool,
    pub selection: SelectionConfig,
}

/// Round timing and the prior filter.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct RoundsConfig {
    pub rounds: usize,
    /// Time between the starts of two rounds (nodes move in between).
    pub period_s: f64,
    /// One two-way exchange.
    pub slot_ms: f64,
    /// A predicted direction must be this far outside the field of view to flag an angle.
    pub prior_margin_deg: f64,
    /// Candidates must be estimated within this fraction of the radio range.
    pub range_fraction: f64,
    /// Measure the most urgent critical edges of a selection that came out loose in one extra
    /// slot of the same round (more nodes localized in the main frame, for latency).
    pub repair: bool,
    /// Each node's carried estimate enters the next round's solve as a soft position prior
    /// whose spread grows with the time since the estimate at this speed (m/s; a
    /// pedestrian's): σ = √(std² + (v·Δt)²). 0: no prior term, warm starts only. Angle
    /// strategies only: the range-only SMACOF baseline holds anchors, so it only starts warm.
    pub prior_speed_mps: f64,
}

impl RoundsConfig {
    /// Whether carried estimates enter the solves as priors (`prior_speed_mps` > 0).
    pub fn carries_priors(&self) -> bool {
        self.prior_speed_mps > 0.0
    }
}

impl Default for RoundsConfig {
    fn default() -> Self {
        Self {
            rounds: 20,
            period_s: 1.0,
            slot_ms: 50.0,
            prior_margin_deg: 10.0,
            range_fraction: 0.95,
            repair: false,
            prior_speed_mps: 1.5,
        }
    }
}

/// One round's figures.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct RoundRow {
    pub round: usize,
    pub t_s: f64,
    /// Exchanges asked for, and the schedule's length.
    pub edges: usize,
    pub latency_ms: f64,
    pub localized: usize,
    pub nodes: usize,
    pub median_error_m: f64,
    pub p90_error_m: f64,
    pub angles_outside_fov: usize,
    pub angles_wrong_by_prior: usize,
    pub subgraphs: usize,
    pub critical_added: usize,
    /// The repair's extra slot (ms; 0 where the round needed none, see `RoundsConfig::repair`).
    pub repair_latency_ms: f64,
    /// Degrees of freedom the round's selection left, as planned (`None`: every reachable
    /// edge measured).
    pub selection_dof: Option<usize>,
    /// Per-node 3D errors of this round (for pooled statistics).
    #[serde(skip)]
    pub errors_m: Vec<f64>,
}

/// What one exchange looked like the last time it was measured.
#[derive(Clone, Copy, Debug)]
struct LinkMemory {
    range_std_m: f64,
    los: bool,
    angle_std_rad: f64,
    /// Ends whose angle survived the filters.
    ends: u8,
    round: usize,
}

/// Runs `cfg.rounds` rounds of `strategy` over `world`; `each` sees every round as it ends.
pub fn run(
    world: &MobileWorld,
    strategy: &Strategy,
    cfg: &RoundsConfig,
    each: &mut dyn FnMut(&RoundRow),
) -> Vec<RoundRow> {
    let n = world.node_count();
    let index: HashMap<&str, usize> = world.ids.iter().enumerate().map(|(i, id)| (id.as_str(), i)).collect();
    let statics = world.static_records();
    let anchors: Vec<usize> = (0..n).filter(|&i| world.is_anchor[i]).collect();
    let defaults = &strategy.solver.measurement;
    let mut prior: Vec<Option<PriorPose>> = vec![None; n];
    // when each carried estimate was made, and its spread then (0 when the solve gave none)
    let mut estimated: Vec<(f64, f64)> = vec![(0.0, 0.0); n];
    let mut memory: HashMap<(usize, usize), LinkMemory> = HashMap::new();
    let mut rows = Vec::with_capacity(cfg.rounds);
    for round in 0..cfg.rounds {
        let t = round as f64 * cfg.period_s;
        let have_prior = prior.iter().any(Option::is_some);
        let (pairs, critical_added, selection_dof, mut latency_ms) = if strategy.select && round > 0 && have_prior {
            let cands = candidates(world, &prior, &memory, round, &anchors, defaults, cfg);
            let sel = select(n, &cands, &anchors, &strategy.selection);
            let pairs: Vec<(usize, usize)> = sel.edges.iter().map(|&k| (cands[k].a, cands[k].b)).collect();
            let latency_ms = crate::rounds::schedule::selection_latency_ms(&pairs, sel.tree_edges, n, cfg.slot_ms);
            (pairs, sel.critical_added, Some(sel.dof), latency_ms)
        } else {
            let pairs = world.reachable(t);
            let latency_ms = crate::rounds::schedule::round_latency_ms(&pairs, n, cfg.slot_ms);
            (pairs, 0, None, latency_ms)
        };
        let mut ranges = world.measure(round as u64, t, &pairs);
        let headings = headings(&statics, &index, &prior, strategy.solver.range_only);
        let priors = cfg.carries_priors() && !strategy.solver.range_only && have_prior;
        let spread: Vec<f64> =
            estimated.iter().map(|&(at, std)| (std * std + (cfg.prior_speed_mps * (t - at)).powi(2)).sqrt()).collect();
        let (mut net, mut to_world, mut local_prior, mut wrong_by_prior) =
            measured_network(&headings, &ranges, &index, &prior, priors.then_some(&spread[..]), strategy, cfg);
        remember(&net, &to_world, round, &mut memory);
        // repair: a selection that came out loose (an angle lost, an exchange lost) gets its
        // most urgent critical edges measured at once, in one extra slot of the same round
        let mut repaired = 0;
        let mut repair_latency_ms = 0.0;
        if cfg.repair && strategy.select && round > 0 && have_prior && strategy.selection.rigidify {
            let mut cands = candidates(world, &prior, &memory, round, &anchors, defaults, cfg);
            let mut at: HashMap<(usize, usize), usize> =
                cands.iter().enumerate().map(|(k, c)| ((c.a.min(c.b), c.a.max(c.b)), k)).collect();
            let mut measured = Vec::with_capacity(net.edges.len());
            for e in &net.edges {
                let (a, b) = (to_world[e.a], to_world[e.b]);
                let key = (a.min(b), a.max(b));
                let k = *at.entry(key).or_insert_with(|| {
                    cands.push(Candidate { a: key.0, b: key.1, ..Candidate::from_edge(e, false) });
                    cands.len() - 1
                });
                cands[k].angle = Candidate::from_edge(e, false).angle;
                measured.push(k);
            }
            let fix = rigidify(n, &cands, measured, &anchors, &strategy.selection);
            // one extra slot at most: a matching of the critical edges, in their priority order
            let mut busy = vec![false; n];
            let extra: Vec<(usize, usize)> = fix.edges[fix.tree_edges..]
                .iter()
                .map(|&k| (cands[k].a, cands[k].b))
                .filter(|&(a, b)| {
                    let free = !busy[a] && !busy[b];
                    if free {
                        busy[a] = true;
                        busy[b] = true;
                    }
                    free
                })
                .collect();
            if !extra.is_empty() {
                repaired = extra.len();
                repair_latency_ms = crate::rounds::schedule::round_latency_ms(&extra, n, cfg.slot_ms);
                latency_ms += repair_latency_ms;
                ranges.extend(world.measure(round as u64, t, &extra));
                (net, to_world, local_prior, wrong_by_prior) =
                    measured_network(&headings, &ranges, &index, &prior, priors.then_some(&spread[..]), strategy, cfg);
                remember(&net, &to_world, round, &mut memory);
            }
        }
        let critical_added = critical_added + repaired;
        let pairs_asked = pairs.len() + repaired;
        // rigid subgraphs or connected components, as the solver config says
        let sol = if have_prior {
            solve_with(&net, &strategy.solver, Options::warm(&local_prior), &mut Quiet)
        } else {
            solve(&net, &strategy.solver, &mut Quiet)
        };
        let subgraphs = sol.report.components.len();
        // next prior: the largest subgraph and whatever is anchored
        let mut size: HashMap<usize, usize> = HashMap::new();
        for p in &sol.poses {
            *size.entry(p.subgraph).or_insert(0) += 1;
        }
        let main = size.iter().max_by_key(|(g, c)| (**c, std::cmp::Reverse(**g))).map(|(g, _)| *g);
        // nodes the round did not place in the main frame keep their last estimate (same frame)
        for p in &sol.poses {
            if p.anchored || Some(p.subgraph) == main {
                let w = to_world[p.node];
                let rotation = p.rotation.or(prior[w].and_then(|q| q.rotation));
                prior[w] = Some(PriorPose { position: p.position, rotation });
                estimated[w] = (t, p.std_m.unwrap_or(0.0));
            }
        }
        let truth = world.truth_at(t);
        let mut records = pose_records(&net, &sol, t);
        if priors {
            // the priors pin each subgraph to the carried frame but are no anchors: a pose is
            // in the world frame only through the real ones
            let mut real: HashMap<usize, usize> = HashMap::new();
            for p in sol.poses.iter().filter(|p| world.is_anchor[to_world[p.node]]) {
                *real.entry(p.subgraph).or_insert(0) += 1;
            }
            let subgraph: HashMap<&str, usize> =
                sol.poses.iter().map(|p| (net.ids[p.node].as_str(), p.subgraph)).collect();
            for r in &mut records {
                let k = subgraph.get(r.id.as_str()).and_then(|g| real.get(g)).copied().unwrap_or(0);
                r.anchored = crate::solve::in_world_frame(k, !strategy.solver.range_only);
            }
        }
        let (summary, per_node) = evaluate(&truth, &records);
        let row = RoundRow {
            round,
            t_s: t,
            edges: pairs_asked,
            latency_ms,
            localized: per_node.len(),
            nodes: n - anchors.len(),
            median_error_m: summary.median_3d_m,
            p90_error_m: summary.p90_3d_m,
            angles_outside_fov: net.stats.angles_outside_fov,
            angles_wrong_by_prior: wrong_by_prior,
            subgraphs,
            critical_added,
            repair_latency_ms,
            selection_dof,
            errors_m: per_node.iter().map(|e| e.error_3d_m).collect(),
        };
        each(&row);
        rows.push(row);
    }
    rows
}

/// The static records with the previous round's yaw estimates as known headings (not for
/// range-only strategies, which use no angles).
fn headings(
    statics: &[Record],
    index: &HashMap<&str, usize>,
    prior: &[Option<PriorPose>],
    range_only: bool,
) -> Vec<Record> {
    statics
        .iter()
        .map(|r| match r {
            Record::Attitude(a) if !range_only => {
                let yaw = index.get(a.node.as_str()).and_then(|&w| prior[w]).and_then(|p| p.rotation);
                let mut a = a.clone();
                a.yaw_rad = yaw.map(|r| crate::model::geometry::ypr_from_rotation(&r).0);
                Record::Attitude(a)
            }
            other => other.clone(),
        })
        .collect()
}

/// A round's network (field-of-view filter, then the prior filter), its node → world index
/// map, the prior in its indices, and how many angles the prior flagged. With `spread`
/// (world indices), each carried position joins the network as a soft anchor of that σ: a
/// position prior, so a node this round's edges leave loose stays where it was.
fn measured_network(
    statics: &[Record],
    ranges: &[crate::model::format::RangeRecord],
    index: &HashMap<&str, usize>,
    prior: &[Option<PriorPose>],
    spread: Option<&[f64]>,
    strategy: &Strategy,
    cfg: &RoundsConfig,
) -> (Network, Vec<usize>, Vec<Option<PriorPose>>, usize) {
    let defaults = &strategy.solver.measurement;
    let records: Vec<Record> = statics.iter().cloned().chain(ranges.iter().cloned().map(Record::Range)).collect();
    let mut net = Network::from_records(&records, defaults);
    let to_world: Vec<usize> = net.ids.iter().map(|id| index[id.as_str()]).collect();
    let local_prior: Vec<Option<PriorPose>> = to_world.iter().map(|&w| prior[w]).collect();
    if let Some(spread) = spread {
        for (i, p) in local_prior.iter().enumerate() {
            let std_m = spread[to_world[i]];
            if let (Some(p), true) = (p, std_m > 0.0) {
                net.anchors.entry(i).or_insert(crate::model::network::Anchor { position: p.position, std_m });
            }
        }
    }
    let wrong = if strategy.prior_filter && prior.iter().any(Option::is_some) {
        let poses: Vec<Option<(Vec3, crate::model::geometry::Mat3)>> =
            local_prior.iter().map(|p| p.and_then(|p| p.rotation.map(|r| (p.position, r)))).collect();
        net.drop_bearings_outside_fov(&poses, (defaults.fov_deg + cfg.prior_margin_deg).to_radians())
    } else {
        0
    };
    (net, to_world, local_prior, wrong)
}

/// Keeps the latest look of every measured exchange (world indices).
fn remember(net: &Network, to_world: &[usize], round: usize, memory: &mut HashMap<(usize, usize), LinkMemory>) {
    for e in &net.edges {
        let (a, b) = (to_world[e.a], to_world[e.b]);
        let angle = [e.bearing_ab, e.bearing_ba].iter().flatten().map(|b| b.std_rad).fold(f64::NAN, f64::min);
        memory.insert(
            (a.min(b), a.max(b)),
            LinkMemory {
                range_std_m: e.range_std_m * (e.reports.max(1) as f64).sqrt(),
                los: e.los != Some(false),
                angle_std_rad: angle,
                ends: u8::from(e.bearing_ab.is_some()) + u8::from(e.bearing_ba.is_some()),
                round,
            },
        );
    }
}

/// Candidate edges the prior makes feasible: estimated within radio range; an angle is
/// expected from each end that sees the other inside its field of view (less the tolerance)
/// given the estimated poses. Pairs never measured take NLOS defaults.
fn candidates(
    world: &MobileWorld,
    prior: &[Option<PriorPose>],
    memory: &HashMap<(usize, usize), LinkMemory>,
    round: usize,
    anchors: &[usize],
    defaults: &MeasurementDefaults,
    cfg: &RoundsConfig,
) -> Vec<Candidate> {
    let placed: Vec<usize> = (0..prior.len()).filter(|&i| prior[i].is_some()).collect();
    let pos: Vec<Vec3> = placed.iter().filter_map(|&i| prior[i].map(|p| p.position)).collect();
    let reach = world.cfg.radio_range_m * cfg.range_fraction;
    let limit = (defaults.fov_deg - defaults.fov_tolerance_deg).to_radians();
    // does i see j inside its field of view? None: the prior cannot tell
    let sees = |i: usize, j: usize| -> Option<bool> {
        match (prior[i], prior[j]) {
            (Some(p), Some(q)) => p.rotation.map(|r| {
                let (az, el) = angles_from_direction(&(r.transpose() * (q.position - p.position)));
                az.abs() <= limit && el.abs() <= limit
            }),
            _ => None,
        }
    };
    // the prior's neighbourhoods, plus every remembered link (a node that left the prior
    // keeps its last links as candidates)
    let mut pairs: Vec<(usize, usize)> = crate::sim::neighbour_pairs(&pos, reach, world.cfg.max_neighbors * 2)
        .into_iter()
        .map(|(x, y)| (placed[x].min(placed[y]), placed[x].max(placed[y])))
        .collect();
    pairs.extend(memory.keys().copied());
    pairs.sort_unstable();
    pairs.dedup();
    pairs
        .into_iter()
        .filter_map(|(a, b)| {
            let distance_m = match (prior[a], prior[b]) {
                (Some(p), Some(q)) => (q.position - p.position).norm(),
                _ => reach, // unknown: as far as may still work
            };
            if distance_m > reach {
                return None;
            }
            let m = memory.get(&(a, b));
            // a link measured in the last two rounds tells which angles it gives; otherwise
            // the estimated poses predict it
            let ends = match m {
                Some(m) if m.round + 2 >= round => m.ends,
                _ => u8::from(sees(a, b).unwrap_or(false)) + u8::from(sees(b, a).unwrap_or(false)),
            };
            let angle_std = m.map_or(defaults.angle_std_rad, |m| {
                if m.angle_std_rad.is_finite() {
                    m.angle_std_rad
                } else {
                    defaults.angle_std_rad
                }
            });
            Some(Candidate {
                a,
                b,
                range_std_m: m.map_or(defaults.nlos_range_std_m, |m| m.range_std_m),
                los: m.is_some_and(|m| m.los),
                angle: (ends > 0).then_some((angle_std, ends)),
                to_anchor: anchors.contains(&a) || anchors.contains(&b),
                distance_m,
            })
        })
        .collect()
}

/// Pooled statistics of a run.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct RunSummary {
    pub name: String,
    /// Mean over all rounds, the cold start included.
    pub round_latency_ms: f64,
    /// Mean over the rounds after the cold start.
    pub steady_round_latency_ms: f64,
    pub edges_per_round: f64,
    pub median_error_m: f64,
    pub p90_error_m: f64,
    /// Localized node-rounds over all node-rounds.
    pub localized_fraction: f64,
    pub angles_outside_fov: usize,
    pub angles_wrong_by_prior: usize,
    /// Rounds whose selection was planned rigid, of the selected rounds (`None`: no selection).
    pub rigid_selections: Option<(usize, usize)>,
}

pub fn summarize(name: &str, rows: &[RoundRow]) -> RunSummary {
    let k = rows.len().max(1) as f64;
    let mut errs: Vec<f64> = rows.iter().flat_map(|r| r.errors_m.iter().copied()).collect();
    errs.sort_by(f64::total_cmp);
    RunSummary {
        name: name.to_string(),
        round_latency_ms: rows.iter().map(|r| r.latency_ms).sum::<f64>() / k,
        steady_round_latency_ms: if rows.len() > 1 {
            rows[1..].iter().map(|r| r.latency_ms).sum::<f64>() / (rows.len() - 1) as f64
        } else {
            f64::NAN
        },
        edges_per_round: rows.iter().map(|r| r.edges as f64).sum::<f64>() / k,
        median_error_m: percentile(&errs, 0.5),
        p90_error_m: percentile(&errs, 0.9),
        localized_fraction: rows.iter().map(|r| r.localized).sum::<usize>() as f64
            / rows.iter().map(|r| r.nodes).sum::<usize>().max(1) as f64,
        angles_outside_fov: rows.iter().map(|r| r.angles_outside_fov).sum(),
        angles_wrong_by_prior: rows.iter().map(|r| r.angles_wrong_by_prior).sum(),
        rigid_selections: {
            let dofs: Vec<usize> = rows.iter().filter_map(|r| r.selection_dof).collect();
            (!dofs.is_empty()).then(|| (dofs.iter().filter(|&&d| d == 0).count(), dofs.len()))
        },
    }
}

/// The ablation ladder of Locate3D's Fig. 14, in order: range-only; range + raw angles;
/// + angle filter; + rigidity; + MST edge selection.
///
/// The selection: paths of angle edges (a strict degree cap of 2, joined by Pósa rotations:
/// two slots), made rigid by critical edges in matchings of one slot each, three at most.
pub fn ablation_ladder(base: &SolverConfig) -> Vec<Strategy> {
    // the NLOS bias prior stays off in the rounds: with the carried priors in every solve it
    // helped 6 of 10 seeds and hurt 4 (docs/results/accuracy.md, "NLOS bias prior")
    let with = |filter_angles: bool, rigid_subgraphs: bool| SolverConfig {
        measurement: MeasurementDefaults { filter_angles, ..base.measurement.clone() },
        rigid_subgraphs,
        nlos_bias_prior_m: 0.0,
        ..base.clone()
    };
    let strategy = |name: &str, solver: SolverConfig, prior_filter, select| Strategy {
        name: name.into(),
        solver,
        prior_filter,
        select,
        selection: SelectionConfig {
            max_degree: 2,
            strict_degree_cap: true,
            critical_slots: 3,
            path_rotations: true,
            ..SelectionConfig::default()
        },
    };
    vec![
        strategy("range-only", SolverConfig { range_only: true, ..with(true, false) }, false, false),
        // raw: no filter, no check, every angle believed
        strategy(
            "range + raw angles",
            SolverConfig {
                angle_robust: base.robust,
                angle_robust_delta: base.robust_delta,
                bearings: crate::solve::bearings::BearingChecks {
                    triangles: false,
                    residual_sigma: 0.0,
                    ..base.bearings.clone()
                },
                ..with(false, false)
            },
            false,
            false,
        ),
        strategy("+ angle filter", with(true, false), true, false),
        strategy("+ rigidity", with(true, true), true, false),
        strategy("+ MST edge selection", with(true, true), true, true),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{MotionConfig, SimConfig};

    #[test]
    fn error_stays_bounded_while_nodes_walk() {
        let cfg = SimConfig::preset("building").unwrap_or_default();
        let rounds = RoundsConfig { rounds: 8, ..RoundsConfig::default() };
        let world = MobileWorld::new(&cfg, &MotionConfig::walking(), 8.0).expect("world");
        assert!(world.mobile.iter().filter(|&&m| m).count() >= 8, "a good share of the nodes walk");
        let moved = (world.positions_at(7.0)[..])
            .iter()
            .zip(world.positions_at(0.0))
            .map(|(a, b)| (a - b).norm())
            .fold(0.0, f64::max);
        assert!(moved > 3.0, "nodes really move ({moved:.1} m)");
        let ladder = ablation_ladder(&SolverConfig::default());
        let full = ladder.last().expect("full system");
        let rows = run(&world, full, &rounds, &mut |_| {});
        assert_eq!(rows.len(), 8);
        for r in &rows {
            assert!(r.localized * 4 >= r.nodes * 3, "round {}: {}/{} localized", r.round, r.localized, r.nodes);
            assert!(r.median_error_m < 5.0, "round {}: median {:.2} m", r.round, r.median_error_m);
        }
        let s = summarize(&full.name, &rows);
        assert!(s.median_error_m < 2.5, "pooled median {:.2} m", s.median_error_m);
        // after the cold start, rounds measure a tree-like selection: far fewer exchanges and slots
        let later = &rows[1..];
        assert!(later.iter().all(|r| r.edges * 2 < rows[0].edges && r.latency_ms < rows[0].latency_ms));
        // every selection is planned rigid, in at most the tree's two slots and three matchings
        assert_eq!(
            s.rigid_selections,
            Some((later.len(), later.len())),
            "{:?}",
            later.iter().map(|r| r.selection_dof).collect::<Vec<_>>()
        );
        assert!(later.iter().all(|r| r.latency_ms <= 5.0 * RoundsConfig::default().slot_ms));
    }

    /// The carried estimates as position priors: a node whose tree edge lost its angle this
    /// round stays localized where it was, instead of falling out of the round.
    #[test]
    fn the_prior_keeps_every_node_localized() {
        let cfg = SimConfig { seed: 2, ..SimConfig::preset("building").unwrap_or_default() };
        let world = MobileWorld::new(&cfg, &MotionConfig::default(), 8.0).expect("world");
        let full = ablation_ladder(&SolverConfig::default()).pop().expect("full system");
        let with = RoundsConfig { rounds: 8, ..RoundsConfig::default() };
        let without = RoundsConfig { prior_speed_mps: 0.0, ..with.clone() };
        let (a, b) = (run(&world, &full, &with, &mut |_| {}), run(&world, &full, &without, &mut |_| {}));
        let share = |rows: &[RoundRow]| rows.iter().map(|r| format!("{}/{}", r.localized, r.nodes)).collect::<Vec<_>>();
        assert!(a.iter().all(|r| r.localized == r.nodes), "with the prior: {:?}", share(&a));
        assert!(b.iter().any(|r| r.localized < r.nodes), "the case this guards: {:?}", share(&b));
        let (sa, sb) = (summarize("with", &a), summarize("without", &b));
        assert!(
            sa.p90_error_m < sb.p90_error_m,
            "p90 {:.2} m with the prior, {:.2} m without",
            sa.p90_error_m,
            sb.p90_error_m
        );
    }

    #[test]
    fn repair_costs_at_most_one_slot_and_localizes_more() {
        let cfg = SimConfig::preset("building").unwrap_or_default();
        let world = MobileWorld::new(&cfg, &MotionConfig::walking(), 8.0).expect("world");
        let ladder = ablation_ladder(&SolverConfig::default());
        let full = ladder.last().expect("full system");
        let plain = RoundsConfig { rounds: 8, ..RoundsConfig::default() };
        let fixed = RoundsConfig { repair: true, ..plain.clone() };
        let a = run(&world, full, &plain, &mut |_| {});
        let b = run(&world, full, &fixed, &mut |_| {});
        assert_eq!(a[0], b[0], "the cold start does not repair");
        let (sa, sb) = (summarize("plain", &a), summarize("repair", &b));
        // the repair's matching fits one slot in every round it runs, and some round needs it
        assert!(
            b.iter().all(|r| r.repair_latency_ms <= plain.slot_ms),
            "{:?}",
            b.iter().map(|r| r.repair_latency_ms).collect::<Vec<_>>()
        );
        assert!(b.iter().any(|r| r.repair_latency_ms > 0.0) && a.iter().all(|r| r.repair_latency_ms == 0.0));
        assert!(sb.localized_fraction >= sa.localized_fraction, "{sa:?} {sb:?}");
    }

    #[test]
    fn same_world_same_noise_for_every_strategy() {
        let cfg = SimConfig::preset("room").unwrap_or_default();
        let world = MobileWorld::new(&cfg, &MotionConfig::walking(), 5.0).expect("world");
        let pairs = world.reachable(2.0);
        assert_eq!(world.measure(3, 2.0, &pairs), world.measure(3, 2.0, &pairs));
        // a subset of the pairs gets exactly the same reports on those pairs
        let some = &pairs[..2];
        let sub = world.measure(3, 2.0, some);
        let all = world.measure(3, 2.0, &pairs);
        assert!(sub.iter().all(|r| all.contains(r)));
    }
}
