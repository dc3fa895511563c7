//! `bench kernels`: the pipeline's kernels timed at each size.

use crate::table::table;
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use std::time::Instant;
use swarmloc::analysis::rigidity::{decompose, rigid_edges};
use swarmloc::model::network::Network;
use swarmloc::rounds::selection::{select, Candidate, SelectionConfig};
use swarmloc::sim::simulate;
use swarmloc::solve::{solve, SolverConfig};

#[derive(Args, Debug)]
pub struct KernelsArgs {
    /// City sizes (comma-separated).
    #[arg(long, value_delimiter = ',')]
    pub sizes: Vec<usize>,
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// One kernel timed at one size.
#[derive(Clone, Debug, Serialize)]
pub struct KernelTiming {
    pub kernel: String,
    pub nodes: usize,
    /// Work items (edges for the graph kernels, messages for encoding).
    pub items: usize,
    pub repetitions: usize,
    /// Median over the repetitions, milliseconds.
    pub median_ms: f64,
}

/// Median wall time of `reps` runs of `f`, milliseconds.
fn time_ms(reps: usize, mut f: impl FnMut()) -> f64 {
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    t[t.len() / 2]
}

/// `bench kernels`: the solver (large path), edge selection, rigidity decomposition and the
/// wire encoding of one round's messages, each at several city sizes.
pub fn bench_kernels(a: &KernelsArgs) -> Result<()> {
    use swarmloc::protocol::wire::{decode, encode, MeasBatch, Message, PoseTable, Term, WirePose, WireRange};
    let sizes = if a.sizes.is_empty() { vec![1_000, 10_000, 100_000] } else { a.sizes.clone() };
    let mut rows: Vec<KernelTiming> = Vec::new();
    for &nodes in &sizes {
        eprintln!("bench kernels: {nodes} nodes …");
        let sc = simulate(&swarmloc::sim::city(nodes, 15, a.seed)?)?;
        let cfg = SolverConfig::default();
        let net = Network::from_records(&sc.records, &cfg.measurement);
        let anchors: Vec<usize> = net.anchors.keys().copied().collect();
        let reps = if nodes >= 50_000 { 1 } else { 3 };
        let mut push = |kernel: &str, items: usize, reps: usize, ms: f64| {
            rows.push(KernelTiming { kernel: kernel.into(), nodes, items, repetitions: reps, median_ms: ms })
        };
        let ms = time_ms(reps, || {
            std::hint::black_box(solve(&net, &cfg, &mut swarmloc::solve::Quiet));
        });
        push("solve", net.edges.len(), reps, ms);
        let cands = Candidate::all(&net);
        let ms = time_ms(3, || {
            std::hint::black_box(select(net.node_count(), &cands, &anchors, &SelectionConfig::default()));
        });
        push("edge selection (Algorithm 1)", cands.len(), 3, ms);
        let edges = rigid_edges(&net);
        let ms = time_ms(3, || {
            std::hint::black_box(decompose(net.node_count(), &edges, &anchors));
        });
        push("rigidity decomposition", edges.len(), 3, ms);
        // one round on the wire: every node's measurement batch, and the pose table
        let adj = net.adjacency();
        let batches: Vec<Message> = (0..net.node_count())
            .map(|i| {
                Message::Measurements(MeasBatch {
                    node: net.ids[i].clone(),
                    round: 1,
                    t: 1.0,
                    sent_unix_us: 0,
                    attitude: net.attitude.get(&i).copied(),
                    anchor: None,
                    ranges: adj[i]
                        .iter()
                        .map(|&k| {
                            let e = &net.edges[k];
                            WireRange {
                                to: net.ids[e.other(i)].clone(),
                                report: swarmloc::model::network::RangeReport {
                                    range_m: e.range_m,
                                    range_std_m: Some(e.range_std_m),
                                    azimuth_rad: Some(0.1),
                                    elevation_rad: Some(0.01),
                                    angle_std_rad: None,
                                    los: e.los,
                                },
                            }
                        })
                        .collect(),
                })
            })
            .collect();
        let ms = time_ms(3, || {
            for m in &batches {
                let bytes = encode(m);
                std::hint::black_box(decode(&bytes).ok());
            }
        });
        push("encode+decode measurement batches", batches.len(), 3, ms);
        let table = Message::Poses(PoseTable {
            term: Term::default(),
            round: 1,
            t: 1.0,
            oldest_sent_unix_us: 0,
            published_unix_us: 0,
            poses: net
                .ids
                .iter()
                .map(|id| WirePose {
                    id: id.clone(),
                    position: [1.0, 2.0, 3.0],
                    rotation: Some([1.0, 0.0, 0.0, 0.0]),
                    roll_pitch: None,
                    std_m: Some(0.5),
                    subgraph: 0,
                    anchored: true,
                })
                .collect(),
            lost: Vec::new(),
            round_latency_ms: 0.0,
            edges: 0,
        });
        let ms = time_ms(3, || {
            let bytes = encode(&table);
            std::hint::black_box(decode(&bytes).ok());
        });
        push("encode+decode pose table", 1, 3, ms);
    }
    if a.json {
        println!("{}", serde_json::to_string(&serde_json::json!({ "kernels": rows }))?);
        return Ok(());
    }
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.kernel.clone(),
                r.nodes.to_string(),
                r.items.to_string(),
                r.repetitions.to_string(),
                format!("{:.2}", r.median_ms),
                format!("{:.3}", r.median_ms * 1e3 / r.items.max(1) as f64),
            ]
        })
        .collect();
    print!("{}", table(&["kernel", "nodes", "items", "reps", "median ms", "µs / item"], &body));
    Ok(())
}
