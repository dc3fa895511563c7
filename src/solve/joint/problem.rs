//! One subgraph of the joint path as its own problem: the sub-network re-indexed locally, and
//! the state every stage works on (positions, rotations, which nodes are placed).

use crate::model::geometry::{Mat3, Vec3};
use crate::model::network::Network;
use crate::solve::report::PriorPose;
use std::collections::HashMap;

/// The nodes held fixed: the hard anchors, or (none, and no soft anchor placed whose prior pegs
/// the map) the first placed node (the gauge).
pub(super) fn gauge(fixed: &[bool], placed: &[bool], soft: &[bool]) -> Vec<bool> {
    let mut hold = fixed.to_vec();
    let pegged = soft.iter().zip(placed).any(|(&s, &p)| s && p);
    if !hold.iter().any(|&h| h) && !pegged {
        if let Some(first) = placed.iter().position(|&p| p) {
            hold[first] = true;
        }
    }
    hold
}

/// A refined start: final cost, state, held nodes, unplaced-node neighbour counts, nodes placed by ranges.
pub(super) type Refined = (f64, State, Vec<bool>, HashMap<usize, usize>, usize);

/// One connected component re-indexed locally (`global[i]` is the network index).
pub(super) struct LocalProblem {
    pub(super) net: Network,
    pub(super) global: Vec<usize>,
    /// `net.adjacency()`, built once: every stage and every start walks it.
    pub(super) adj: Vec<Vec<usize>>,
}

pub(super) struct State {
    pub(super) x: Vec<Vec3>,
    pub(super) rot: Vec<Option<Mat3>>,
    pub(super) placed: Vec<bool>,
}

impl LocalProblem {
    pub(super) fn new(net: &Network, nodes: &[usize]) -> Self {
        let sub = net.induced(nodes);
        let adj = sub.adjacency();
        Self { net: sub, global: nodes.to_vec(), adj }
    }

    pub(super) fn bearing_count(&self) -> usize {
        self.net.edges.iter().map(|e| usize::from(e.bearing_ab.is_some()) + usize::from(e.bearing_ba.is_some())).sum()
    }

    /// Nodes that are anchors surveyed to some σ (`std_m` > 0): their priors peg the frame.
    pub(super) fn soft_anchors(&self) -> Vec<bool> {
        (0..self.net.node_count()).map(|i| self.net.anchors.get(&i).is_some_and(|a| a.std_m > 0.0)).collect()
    }

    /// Nodes that are anchors with a known position (`std_m` 0).
    pub(super) fn hard_anchors(&self) -> Vec<bool> {
        (0..self.net.node_count()).map(|i| self.net.anchors.get(&i).is_some_and(|a| a.std_m == 0.0)).collect()
    }

    /// A state from a prior estimate; hard anchors at their known positions.
    pub(super) fn prior_state(&self, prior: &[Option<PriorPose>], with_rotations: bool) -> State {
        let mut st = State {
            x: prior.iter().map(|p| p.map_or(Vec3::zeros(), |p| p.position)).collect(),
            rot: prior.iter().map(|p| if with_rotations { p.and_then(|p| p.rotation) } else { None }).collect(),
            placed: prior.iter().map(Option::is_some).collect(),
        };
        for (i, a) in &self.net.anchors {
            if a.std_m == 0.0 {
                st.x[*i] = a.position;
                st.placed[*i] = true;
            }
        }
        st
    }
}
