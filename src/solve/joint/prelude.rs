//! What every stage of the joint path uses: the shared geometry, network and solver types, and
//! the subgraph's problem and state ([`super::problem`]).

pub(super) use super::problem::{gauge, LocalProblem, Refined, State};
pub(super) use crate::model::geometry::{rot_z, Mat3, Vec3};
pub(super) use crate::model::network::{Edge, Network};
pub(super) use crate::solve::config::{in_world_frame, SolverConfig};
pub(super) use crate::solve::mds::{smacof, StressEdge, StressProblem};
pub(super) use crate::solve::multilateration::multilaterate;
pub(super) use crate::solve::orientation::{wahba, wahba_consensus, yaw_clusters, BearingPair};
pub(super) use crate::solve::report::StartPoses;
pub(super) use crate::solve::report::{
    ComponentReport, NodePose, PriorPose, RefinementEnd, Solution, Stage, StageObserver, UnplacedReason,
};
pub(super) use crate::sparse::SymmetricBuilder;
pub(super) use rayon::prelude::*;
pub(super) use std::collections::HashMap;
