//! `bench graph`: rigidity and edge selection at city density.

use crate::table::table;
use anyhow::Result;
use clap::Args;
use serde::Serialize;
use std::time::Instant;
use swarmloc::model::network::Network;
use swarmloc::sim::simulate;

#[derive(Args, Debug)]
pub struct GraphArgs {
    /// Scenario seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    #[arg(long)]
    pub json: bool,
}

/// Edge selection and rigidity at city density: 1,000, 10,000 and 100,000 nodes (15 anchors).
pub(super) fn bench_graph(a: &GraphArgs) -> Result<()> {
    use swarmloc::analysis::rigidity::{decompose, rigid_edges};
    use swarmloc::rounds::selection::{select, Candidate, SelectionConfig};
    #[derive(Serialize)]
    struct Row {
        nodes: usize,
        edges: usize,
        angle_edges: usize,
        sim_ms: f64,
        network_ms: f64,
        rigidity_ms: f64,
        subgraphs: usize,
        dof: usize,
        approximate_components: usize,
        mst_ms: f64,
        selected: usize,
        selected_dof: usize,
    }
    let mut rows = Vec::new();
    for nodes in [1_000usize, 10_000, 100_000] {
        let cfg = swarmloc::sim::city(nodes, 15, a.seed)?;
        let t0 = Instant::now();
        let sc = simulate(&cfg)?;
        let sim_ms = t0.elapsed().as_secs_f64() * 1e3;
        let t0 = Instant::now();
        let net = Network::from_records(&sc.records, &swarmloc::model::network::MeasurementDefaults::default());
        let network_ms = t0.elapsed().as_secs_f64() * 1e3;
        let anchors: Vec<usize> = net.anchors.keys().copied().collect();
        let t0 = Instant::now();
        let d = decompose(net.node_count(), &rigid_edges(&net), &anchors);
        let rigidity_ms = t0.elapsed().as_secs_f64() * 1e3;
        let cands = Candidate::all(&net);
        let t0 = Instant::now();
        let sel = select(net.node_count(), &cands, &anchors, &SelectionConfig::default());
        let mst_ms = t0.elapsed().as_secs_f64() * 1e3;
        eprintln!("{nodes} nodes: rigidity {rigidity_ms:.0} ms, selection {mst_ms:.0} ms");
        rows.push(Row {
            nodes,
            edges: net.edges.len(),
            angle_edges: net.edges.iter().filter(|e| e.has_angle()).count(),
            sim_ms,
            network_ms,
            rigidity_ms,
            subgraphs: d.subgraphs,
            dof: d.dof,
            approximate_components: d.approximate_components,
            mst_ms,
            selected: sel.edges.len(),
            selected_dof: sel.dof,
        });
    }
    if a.json {
        println!("{}", serde_json::to_string(&serde_json::json!({ "rows": rows }))?);
        return Ok(());
    }
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            vec![
                r.nodes.to_string(),
                r.edges.to_string(),
                r.angle_edges.to_string(),
                format!("{:.0}", r.sim_ms),
                format!("{:.0}", r.rigidity_ms),
                format!("{} / {}", r.subgraphs, r.dof),
                r.approximate_components.to_string(),
                format!("{:.0}", r.mst_ms),
                format!("{} / {}", r.selected, r.selected_dof),
            ]
        })
        .collect();
    print!(
        "{}",
        table(
            &[
                "nodes",
                "edges",
                "angle edges",
                "sim ms",
                "rigidity ms",
                "subgraphs / dof",
                "approx.",
                "selection ms",
                "selected / dof"
            ],
            &body
        )
    );
    Ok(())
}
