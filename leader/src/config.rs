//! Leader settings (`configs/leader.toml`).

use serde::{Deserialize, Serialize};
use swarmloc::solve::SolverConfig;

/// Leader settings (`configs/leader.toml`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LeaderConfig {
    pub swarm: String,
    /// Subgraphs in a plan; 0 = one per live leader when the plan is made.
    pub subgraphs: usize,
    /// How long a leader waits after a round's first batch for the rest of it (ms).
    pub collect_ms: u64,
    /// A node not heard from for this many rounds is reported lost.
    pub silent_rounds: u64,
    /// Round period of the agents (ms); used to turn silence into rounds.
    pub round_period_ms: u64,
    /// Start of the agents' round 0 (µs since the Unix epoch); 0 = taken from the first batch.
    pub epoch_unix_us: u64,
    /// A node's rounds within this much of the leader's clock (ms) are taken as they are;
    /// beyond, a single batch is refused and a clock that stays off is re-stamped (see
    /// `admission::RoundClock`).
    pub clock_window_ms: u64,
    /// Batches count only from nodes whose agent holds a liveliness token (a node nobody
    /// announced is not one of the swarm's).
    pub require_tokens: bool,
    /// A node neither heard from for this many rounds nor holding a token is forgotten.
    pub forget_after_rounds: u64,
    /// The most nodes a leader holds; batches of further new nodes are refused.
    pub max_nodes: usize,
    /// An aggregator that holds its token but publishes no table for this long (ms), after
    /// tables have come, is passed over: the next leader takes over.
    pub stalled_aggregator_ms: u64,
    /// A leader that starts listens this long (ms) before it may take over as aggregator: leaders
    /// started together see each other first, and a restarted one learns the swarm's epoch from
    /// the others' tables.
    pub join_ms: u64,
    /// Exchange slot of the latency model (ms).
    pub slot_ms: f64,
    /// The aggregator re-issues its plan this often (rounds), for leaders that join late, and
    /// re-partitions at most this often when new nodes appeared.
    pub replan_every_rounds: u64,
    /// The first partition waits until no new node has appeared for this many rounds.
    pub settle_rounds: u64,
    /// LM iterations of a warm solve (subgraphs, and the aggregator's refinement) on the
    /// multi-start solver; solves that take the large path use `warm_large_iterations` and
    /// `solver.large.relative_tolerance` instead.
    pub refine_iterations: usize,
    /// LM iterations of a warm solve on the large-network path (`solver.large.min_nodes` nodes or
    /// more): the map is refined again with every round, so each solve only has to follow it.
    pub warm_large_iterations: usize,
    /// Publish each node's pose on its own key as well as the table.
    pub per_node_poses: bool,
    /// Each leader checks the basin of each subgraph it serves this often (rounds; 0 = never),
    /// see [`BasinJob`].
    pub basin_check_rounds: u64,
    /// While a subgraph's checks agree with the map, its interval doubles up to this (rounds):
    /// each leader checks each subgraph it serves, so the checks' work grows with the number of
    /// subgraphs; a check that is adopted, a new plan or a take-over start again from
    /// `basin_check_rounds`.
    pub basin_check_max_rounds: u64,
    /// The searches after convergence a basin check (a cold large-path solve) runs: its
    /// `[large] repair_passes` (the relocation's repair always runs). They doubled a 1,000-node
    /// check on the worker thread, which competes with the round's solve: campus p99 125–140 ms
    /// with the solver's 4, 77–95 ms with none, the same median (0.19 m).
    pub basin_repair_passes: usize,
    /// A basin check's map is adopted only when its cost is lower than the current map's,
    /// refined on the same network, by more than this fraction, and it moves some node farther
    /// than `basin_adopt_m` (m) from the current map or turns one by more than 45° (or it places
    /// a node the map lacks): a different basin moves or turns a group, the same one moves by
    /// its noise and the nodes' motion since the check's round.
    pub basin_adopt_margin: f64,
    pub basin_adopt_m: f64,
    /// How the aggregator weighs the ties between subgraphs (see [`crate::stitch`]).
    pub stitch: crate::stitch::StitchSettings,
    /// Each node's large-path `std_m` (the selected inversion of its subgraph's factor: 12 ms
    /// of a 30 ms solve at 1,000 nodes) is computed once every this many solves of the subgraph
    /// and carried in the tables between (1 = every solve; 0 = never).
    pub uncertainty_every_tables: u64,
    /// A leader sends the links it has seen measured with every this many solutions of a
    /// subgraph (the first included): the aggregator, which hears only its own subgraphs and
    /// the nodes no plan names, partitions the swarm from them.
    pub links_every_solves: u64,
    /// LM stops a warm solve when a step lowers the cost by less than this fraction (the
    /// multi-start solver, as `refine_iterations`).
    pub warm_relative_tolerance: f64,
    /// Rounds of measurements each solve fuses (repeated reports of an edge are averaged):
    /// static nodes gain accuracy and a stable map; 1 = each round on its own.
    pub window_rounds: usize,
    /// After each solve, send the subgraph's nodes the peers Algorithm 1 selects (the minimum
    /// spanning tree by area of uncertainty plus critical edges, see [`crate::links`]); off:
    /// every node measures every peer it reaches, every round.
    pub select_edges: bool,
    /// With `select_edges`: rounds that are a multiple of this are full rounds, where every
    /// node measures all it reaches (new links are found there); 0 = never. At most
    /// `window_rounds`, so that every solve fuses a full round (building, 3 leaders, before
    /// the NLOS cap of [`Self::fused_solver`]: every 20 rounds, median 2.6-2.7 m; every 10,
    /// 1.8 m).
    pub full_round_every: u64,
    /// A link not measured for this many rounds is no longer a candidate.
    pub link_memory_rounds: u64,
    /// Links already selected count with their area of uncertainty times this (1 = no
    /// preference): fewer schedule changes (see [`crate::links`]).
    pub selection_stickiness: f64,
    /// The prior angle filter of the rounds in every solve: a bearing of a node with known
    /// roll/pitch whose peer the previous map puts outside its array's field of view plus this
    /// margin (degrees) is dropped, the range kept; negative = off. Building, 3 leaders, 30 s,
    /// five interleaved pairs: median 1.19–1.27 m against 1.21–1.28 m without (lower in each
    /// pair), p90 1.80–1.93 against 1.85–1.97 m; campus, one pair: 0.190 against 0.195 m.
    pub prior_fov_margin_deg: f64,
    pub selection: swarmloc::rounds::selection::SelectionConfig,
    pub solver: SolverConfig,
}

impl Default for LeaderConfig {
    fn default() -> Self {
        Self {
            swarm: "default".into(),
            subgraphs: 0,
            collect_ms: 20,
            silent_rounds: 20,
            round_period_ms: 50,
            epoch_unix_us: 0,
            clock_window_ms: 1000,
            require_tokens: true,
            forget_after_rounds: 200,
            max_nodes: 200_000,
            stalled_aggregator_ms: 1500,
            join_ms: 300,
            slot_ms: 50.0,
            replan_every_rounds: 20,
            settle_rounds: 5,
            refine_iterations: 20,
            warm_large_iterations: 1,
            per_node_poses: true,
            basin_check_rounds: 10,
            basin_check_max_rounds: 80,
            basin_repair_passes: 0,
            basin_adopt_margin: 0.02,
            basin_adopt_m: 2.0,
            window_rounds: 10,
            warm_relative_tolerance: 1e-4,
            stitch: crate::stitch::StitchSettings::default(),
            uncertainty_every_tables: 10,
            links_every_solves: 20,
            select_edges: true,
            full_round_every: 10,
            link_memory_rounds: 60,
            selection_stickiness: 0.5,
            prior_fov_margin_deg: 10.0,
            selection: swarmloc::rounds::selection::SelectionConfig::default(),
            solver: SolverConfig::default(),
        }
    }
}

impl LeaderConfig {
    /// The solver settings of the leaders' solves. With `select_edges` the window holds the
    /// selected edges of every round but the other links of its full rounds only: an NLOS
    /// range's reports then count as at most those of its full rounds (both ends each), so
    /// that the link biases of the edges measured every round do not outweigh the rest
    /// (building, 3 leaders, 100 rounds: tables drifted to 4 m median without it). Unless
    /// `solver.measurement.nlos_max_reports` is set.
    pub fn fused_solver(&self) -> SolverConfig {
        let mut s = self.solver.clone();
        if self.select_edges && self.full_round_every > 0 && s.measurement.nlos_max_reports == 0 {
            let full_rounds = (self.window_rounds as u64).div_ceil(self.full_round_every).max(1);
            s.measurement.nlos_max_reports = 2 * full_rounds as usize;
        }
        s
    }
}
