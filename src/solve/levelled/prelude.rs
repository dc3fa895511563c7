//! What every stage of the levelled path uses: the shared geometry, network and solver types,
//! and the path's own state ([`super::state`]).

pub(super) use super::state::{bearing_obs, components, Estimate, Obs};
pub(super) use crate::model::geometry::{kabsch, rot_z, Mat3, Vec3};
pub(super) use crate::model::network::Network;
pub(super) use crate::solve::clock::{Clock, Deadline};
pub(super) use crate::solve::config::{LargeConfig, SolverConfig};
pub(super) use crate::solve::orientation::{wahba, yaw_clusters, BearingPair, YawClusters};
pub(super) use crate::solve::report::StartPoses;
pub(super) use crate::solve::report::{
    ComponentReport, NodePose, PriorPose, RefinementEnd, Solution, Stage, StageObserver, UnplacedReason,
};
pub(super) use rayon::prelude::*;
pub(super) use std::collections::VecDeque;
