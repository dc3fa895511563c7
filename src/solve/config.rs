//! The solver's settings (`configs/solver.toml`): measurement defaults, the robust kernel, the
//! joint path's search and the levelled path's `[large]` table.

use crate::model::network::{MeasurementDefaults, Network};
use crate::model::robust::RobustKernel;
use crate::solve::mds::SmacofConfig;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SolverConfig {
    pub measurement: MeasurementDefaults,
    /// The ranges' kernel.
    pub robust: RobustKernel,
    /// Kernel threshold in standard deviations.
    pub robust_delta: f64,
    /// The bearings' kernel in a cold solve. A redescending one (Cauchy), whose pull of an angle
    /// far off the solution goes to zero, places more of the scenes dominated by wrong angles
    /// (`bench robustness`: 30 failures of 100 against Huber's 33) but lets the 32-node LOS
    /// building's seed 5 slide from a right start into a wrong basin (6.6 m against 0.10 m):
    /// Huber by default.
    pub angle_robust: RobustKernel,
    /// Its threshold in standard deviations.
    pub angle_robust_delta: f64,
    pub angle_weight: f64,
    pub max_iterations: usize,
    /// LM ↔ Wahba alternations.
    pub outer_rounds: usize,
    pub range_only: bool,
    pub smacof: SmacofConfig,
    pub exact_std_max_nodes: usize,
    /// Also try a range-only (SMACOF) start when angles do not reach every node of a
    /// component up to this size; the start that refines to the lower cost wins.
    pub range_start_max_nodes: usize,
    /// Angle initialisations grown from this many different seed clusters; the one that
    /// refines to the lowest cost wins.
    pub init_seeds: usize,
    /// Sweeps of per-node relocation (fixes grossly misplaced nodes) after refinement.
    pub relocation_sweeps: usize,
    /// LM stops when an accepted step lowers the cost by less than this fraction.
    pub relative_tolerance: f64,
    /// …and no variable moves by more than this (metres, or radians for rotations).
    pub step_tolerance_m: f64,
    /// LM iterations used to screen candidate starts before the best is refined fully.
    pub screen_iterations: usize,
    /// Skip the range-only candidate when angles already place more than this fraction of the
    /// nodes (above 1: never skipped — the default, since wrong angles place nodes too).
    pub range_start_skip_fraction: f64,
    /// Solve each rigid subgraph on its own ([`crate::analysis::rigidity`]) instead of each connected
    /// component; the critical edges between subgraphs are not used.
    pub rigid_subgraphs: bool,
    /// Which bearings to believe ([`crate::solve::bearings`]).
    pub bearings: crate::solve::bearings::BearingChecks,
    /// Which ranges are NLOS, fitted to a first solve's residuals ([`crate::solve::nlos`]).
    pub nlos: crate::solve::nlos::NlosModelConfig,
    /// The path for large networks ([`crate::solve::levelled`]).
    pub large: LargeConfig,
    /// Mean of the positive bias expected on NLOS ranges — edges at least half of whose
    /// reports are flagged `los: false` — as an exponential prior (m; 0: off). Such a range
    /// measured longer than the solution by more than σ²/μ then costs linearly, not
    /// quadratically: the MAP cost with the link's bias minimised out ([`RobustKernel::range`]).
    /// The offline rounds ([`crate::rounds::ablation_ladder`]) keep it off.
    pub nlos_bias_prior_m: f64,
    /// ...applied to a network only where at least this share of its edges are NLOS so: where
    /// NLOS is rare, many of the flags are on LOS links, and the prior costs accuracy.
    pub nlos_bias_prior_min_share: f64,
}

/// Whether a solved group with `anchors` anchors is in the world frame: three pin it, two do
/// when angles fix the rotation about their axis.
pub fn in_world_frame(anchors: usize, with_angles: bool) -> bool {
    anchors >= 3 || (anchors >= 2 && with_angles)
}

fn mostly_nlos(e: &crate::model::network::Edge) -> bool {
    e.nlos_reports > 0 && 2 * e.nlos_reports >= e.reports
}

impl SolverConfig {
    /// κ = σ/μ of an edge's one-sided range cost, when the NLOS bias prior applies to it: at
    /// least half of its reports flagged it NLOS (a window of ten reports of a LOS link often
    /// holds one wrong flag).
    pub fn one_sided(&self, e: &crate::model::network::Edge) -> Option<f64> {
        (self.nlos_bias_prior_m > 0.0 && mostly_nlos(e)).then(|| e.range_std_m / self.nlos_bias_prior_m)
    }

    /// Whether `net` takes the levelled path ([`crate::solve::levelled`]): networks of
    /// `[large] min_nodes` or more, unless the solve is range-only.
    pub fn takes_levelled_path(&self, net: &Network) -> bool {
        !self.range_only && net.node_count() >= self.large.min_nodes
    }

    /// This config for `net`: the NLOS bias prior switched off where too few of its edges are
    /// mostly flagged NLOS (`nlos_bias_prior_min_share`).
    pub(crate) fn for_network(&self, net: &Network) -> std::borrow::Cow<'_, SolverConfig> {
        let flagged = net.edges.iter().filter(|e| mostly_nlos(e)).count();
        let share = flagged as f64 / net.edges.len().max(1) as f64;
        if self.nlos_bias_prior_m > 0.0 && share < self.nlos_bias_prior_min_share {
            std::borrow::Cow::Owned(SolverConfig { nlos_bias_prior_m: 0.0, ..self.clone() })
        } else {
            std::borrow::Cow::Borrowed(self)
        }
    }
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            measurement: MeasurementDefaults::default(),
            robust: RobustKernel::Huber,
            robust_delta: 2.0,
            angle_robust: RobustKernel::Huber,
            angle_robust_delta: 2.0,
            angle_weight: 1.0,
            max_iterations: 50,
            outer_rounds: 2,
            range_only: false,
            smacof: SmacofConfig::default(),
            exact_std_max_nodes: 300,
            range_start_max_nodes: 2000,
            init_seeds: 3,
            relocation_sweeps: 3,
            relative_tolerance: 1e-7,
            step_tolerance_m: 1e-4,
            screen_iterations: 30,
            range_start_skip_fraction: 1.5,
            rigid_subgraphs: true,
            bearings: crate::solve::bearings::BearingChecks::default(),
            nlos: crate::solve::nlos::NlosModelConfig::default(),
            large: LargeConfig::default(),
            nlos_bias_prior_m: 1.0,
            nlos_bias_prior_min_share: 0.4,
        }
    }
}
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LargeConfig {
    /// `solve` takes this path for networks with at least this many nodes (range-only solves
    /// keep the SMACOF baseline).
    pub min_nodes: usize,
    /// Levenberg–Marquardt iterations of the refinement.
    pub iterations: usize,
    /// ...of a refinement that starts from a prior covering the network (a warm solve that
    /// follows a known map; where the prior covers less than half, the start is cold and
    /// `iterations` apply).
    pub warm_iterations: usize,
    /// Whether such a warm refinement also moves nodes stuck in a wrong basin to their best
    /// local candidate, as a cold one does (a runtime whose basin checks do that turns it off).
    pub warm_relocation: bool,
    /// The refinement stops when an iteration lowers the cost by less than this fraction...
    pub relative_tolerance: f64,
    /// ...and (cold solves) its median node moved less than this (m). The cost alone stops too early: a
    /// long-wavelength distortion (the map bent across hundreds of metres) costs little, so
    /// removing it lowers the cost by a fraction of a percent an iteration while every node
    /// still moves tens of centimetres (100k city, seed 2: stopped with the median step at
    /// 0.32 m and rising, median error 0.81 m against 0.56 m once it had settled).
    pub step_tolerance_m: f64,
    /// The relocation (and first basin repair) of a cold solve waits until an iteration's median step is below
    /// this (m) as well as its gain below 5 % (or halfway): before the map has settled, a node
    /// far from its peers' fit is no sign of a wrong basin.
    pub relocation_step_m: f64,
    /// Cold solves: heights from the bearings' elevations before the refinement (see
    /// `level_heights`), instead of the start's one height for all.
    pub heights_from_elevations: bool,
    /// Robust kernel threshold (standard deviations) of the bearings of links no report
    /// flagged NLOS; the others, and every range, keep `robust_delta`, as do these when it is
    /// not set (the default). Wrong angles are already dropped by the field-of-view filter, so a
    /// LOS bearing 2–3σ off is mostly noise, and at city scale these few bearings are what
    /// tells a group of range-only nodes from its mirror image. Measured with 3 (docs/results/city-scale.md,
    /// "City scale: known gaps"): better tails at 10k (p90 −1 to −8 %, LOS RMSE −1 to −23 %), but
    /// 100k medians 2–3 % worse, so it is not the default.
    pub los_angle_delta: Option<f64>,
    /// After a cold refinement, re-solve the groups of nodes whose cost is far above the
    /// rest's (a group stuck in a wrong basin: folded or twisted as a whole, which no per-node
    /// move or Newton step undoes) on their own, with the nodes around them held as anchors,
    /// from two starts (grown inward from them, and mirrored through their plane: see
    /// `solve_group`); kept where the group's cost drops.
    pub repair_basins: bool,
    /// A node is a suspect when its cost exceeds this multiple of the median node's.
    pub repair_cost_factor: f64,
    /// Groups (suspects and their peers) larger than this are left as they are.
    pub repair_max_nodes: usize,
    /// Refinement iterations after a repair moved some group.
    pub repair_iterations: usize,
    /// Repairs once the refinement has converged or run out of iterations (one more always
    /// runs where the relocation does), each followed by up to `repair_iterations` global
    /// iterations...
    pub repair_passes: usize,
    /// ...in which a group neither start improves is also searched by the small-network
    /// solver's multi-start (its seed clusters, policies and SMACOF range start)...
    pub repair_search: bool,
    /// ...in networks up to this many nodes (beyond, a global iteration costs a second or more).
    pub repair_passes_max_nodes: usize,
    /// Suspects a group needs to be tried.
    pub repair_min_suspects: usize,
    /// In the search passes, a node with a range residual over this many standard deviations
    /// (on a link no report flagged NLOS) seeds a group of its own, whatever its cost: it, its
    /// peers, and every node with three edges or more into the group, grown to a fixpoint. This
    /// finds a rigid cluster turned about the node it hangs on, whose single suspect (the end
    /// of a misfit range) the groups of suspects never try. 0 turns it off.
    pub repair_gross_sigma: f64,
    /// ...at most this many such groups a pass, the largest residuals first...
    pub repair_gross_groups: usize,
    /// ...and a group that grows to this many nodes is dropped (its growth found no cluster
    /// hanging on a few nodes, only the dense rest of the network).
    pub repair_gross_max_nodes: usize,
    /// Networks up to this many nodes get each node's `std_m`: the marginal covariance of its
    /// position from the refinement's last Gauss–Newton information matrix (its factor's
    /// selected inversion: 0.11–0.13 s at 10⁴ nodes, 2.3 s and 340 MB at 10⁵); larger ones
    /// report none. 0 turns it off.
    pub uncertainty_max_nodes: usize,
    /// A solve's time budget (s, from the solve's start: orientation, start and refinement):
    /// the refinement stops before an iteration it expects — from the last one's time — to end
    /// past it, and reports [`RefinementEnd::TimeBudget`]. For a map by a deadline; results
    /// then depend on the machine's speed. Unset (the default): none.
    pub time_budget_s: Option<f64>,
    /// Cold solves of a network whose largest component has at least this many nodes go by
    /// tiles ([`crate::solve::tiles`]): cut into tiles of about `tile_nodes` nodes, each solved on
    /// its own with a halo of `tile_halo_hops` hops, all stitched by their shared nodes and
    /// the hard anchors. Time and memory then grow linearly with the nodes; the map is less
    /// accurate than one solved whole (100k city, 15 anchors: 8.5 s, 0.4 GiB, median 0.93 m,
    /// against 12.9 s, 1.1 GiB, 0.54 m whole).
    pub tiled_min_nodes: usize,
    /// ...0 turns tiling off. Smaller tiles were no faster and worse (100k city: 2,500 nodes
    /// 7.6 m, 5,000 nodes 1.85 m median with a halo of 2 hops, against 1.19 m at 10,000).
    pub tile_nodes: usize,
    /// Halo depth (hops). 100k city, seeds 1 and 2, 15 anchors and 1 (anchor weight 10 in
    /// the stitch then): medians 1.19 / 1.13 / 1.75 / 1.03 m at 2 hops, 1.01 / 1.03 / 1.39 /
    /// 0.83 m at 3 (+0.6–0.8 s), 1.19 / 1.00 / 0.87 / 1.07 m at 4. The tiles' edges are where
    /// their maps are worst, and a wider halo moves the edge away from the nodes a tile keeps.
    pub tile_halo_hops: u32,
    /// The Levenberg–Marquardt damping of a variable is `λ·max(dᵢ, damping_floor·mean d)`,
    /// `d` the normal equations' diagonal; 0 (the default): `λ·max(dᵢ, 10⁻⁹)`. With next to
    /// no curvature (a node whose every residual the robust kernel has all but switched off)
    /// a variable is otherwise not damped at all: one such node took a 1.4 km step in a tile's
    /// first iteration, and every damping after it raised the cost (see `crate::solve::tiles`, which
    /// sets 10⁻³ for its tiles).
    pub damping_floor: f64,
}

impl Default for LargeConfig {
    fn default() -> Self {
        Self {
            min_nodes: 250,
            iterations: 20,
            warm_iterations: 20,
            warm_relocation: true,
            relative_tolerance: 2e-3,
            step_tolerance_m: 0.05,
            relocation_step_m: 1.0,
            heights_from_elevations: true,
            los_angle_delta: None,
            repair_basins: true,
            repair_cost_factor: 8.0,
            repair_max_nodes: 200,
            repair_iterations: 4,
            repair_passes: 4,
            repair_search: true,
            repair_passes_max_nodes: 20_000,
            repair_min_suspects: 3,
            repair_gross_sigma: 6.0,
            repair_gross_groups: 32,
            repair_gross_max_nodes: 60,
            uncertainty_max_nodes: 20_000,
            time_budget_s: None,
            tiled_min_nodes: 50_000,
            tile_nodes: 10_000,
            tile_halo_hops: 3,
            damping_floor: 0.0,
        }
    }
}
