//! What a leader remembers of the links it has seen measured, and the schedules it selects
//! from them: Locate3D's Algorithm 1 ([`swarmloc::rounds::selection::select`]) in the live runtime.
//!
//! After each solve of a subgraph the leader [`LinkBook::learn`]s the edges of the network it
//! solved (the window's reports: range spread, LOS flag, the angles that survived the filters)
//! and selects, over the links among the nodes the solve placed, the minimum spanning tree by
//! area of uncertainty plus its critical edges, with lengths from the solution. A node then
//! measures only its selected peers, except in full rounds (every `full_every_rounds`), where
//! every node measures all it reaches so that new links are found. A link not seen for
//! `memory_rounds` is forgotten (the peers moved apart, or one of them left).
//!
//! Links of the previous selection count with their area of uncertainty times `stickiness`
//! (≤ 1): without it nearly equal trees trade places from one solve to the next as the
//! window slides, and each change is a schedule message (at 1,000 nodes about half the nodes
//! got a new schedule after every solve).

use std::collections::{BTreeMap, HashMap, HashSet};
use swarmloc::model::network::Network;
use swarmloc::protocol::wire::WirePose;
use swarmloc::rounds::selection::{select, Candidate, SelectionConfig};

/// How a link looked the last time it was measured.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Seen {
    /// As a candidate (its indices unused: the book keys links by node name).
    look: Candidate,
    round: u64,
    /// In the last selection among its ends.
    selected: bool,
}

/// The links a leader has seen, keyed by the lower node id, then the higher.
#[derive(Default)]
pub struct LinkBook {
    seen: HashMap<String, HashMap<String, Seen>>,
    anchors: HashSet<String>,
}

/// A link's ends, lower id first (the book's keys).
fn ordered<'a>(x: &'a str, y: &'a str) -> (&'a str, &'a str) {
    if x < y {
        (x, y)
    } else {
        (y, x)
    }
}

impl LinkBook {
    /// Remembers every edge of `net` as seen in `round` (the newest round the network fuses).
    pub fn learn(&mut self, net: &Network, round: u64) {
        for &i in net.anchors.keys() {
            if !self.anchors.contains(&net.ids[i]) {
                self.anchors.insert(net.ids[i].clone());
            }
        }
        for e in &net.edges {
            let (lo, hi) = ordered(&net.ids[e.a], &net.ids[e.b]);
            let look = Candidate::from_edge(e, false);
            let inner = match self.seen.get_mut(lo) {
                Some(m) => m,
                None => self.seen.entry(lo.to_string()).or_default(),
            };
            match inner.get_mut(hi) {
                Some(s) => (s.look, s.round) = (look, round),
                None => {
                    inner.insert(hi.to_string(), Seen { look, round, selected: false });
                }
            }
        }
    }

    /// Links remembered (for reports and tests).
    pub fn len(&self) -> usize {
        self.seen.values().map(HashMap::len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Forgets the links last seen before `round`.
    pub fn forget_before(&mut self, round: u64) {
        for inner in self.seen.values_mut() {
            inner.retain(|_, s| s.round >= round);
        }
        self.seen.retain(|_, inner| !inner.is_empty());
    }

    /// Algorithm 1 over the links among the nodes `poses` place (lengths from their positions):
    /// each such node's selected peers, sorted. A node the selection leaves without an edge is
    /// absent (it should measure every peer it reaches).
    pub fn select(
        &mut self,
        poses: &[WirePose],
        cfg: &SelectionConfig,
        stickiness: f64,
    ) -> BTreeMap<String, Vec<String>> {
        let index: HashMap<&str, usize> = poses.iter().enumerate().map(|(i, p)| (p.id.as_str(), i)).collect();
        let mut cands = Vec::new();
        for (a, p) in poses.iter().enumerate() {
            let Some(inner) = self.seen.get(&p.id) else { continue };
            for (other, s) in inner {
                let Some(&b) = index.get(other.as_str()) else { continue };
                let q = &poses[b];
                let d = ((0..3).map(|k| (p.position[k] - q.position[k]).powi(2)).sum::<f64>()).sqrt();
                let to_anchor = self.anchors.contains(&p.id) || self.anchors.contains(other);
                // the area goes with the range variance: σ × √stickiness makes it × stickiness
                let range_std_m = if s.selected {
                    s.look.range_std_m * stickiness.clamp(0.0, 1.0).sqrt()
                } else {
                    s.look.range_std_m
                };
                cands.push(Candidate { a, b, to_anchor, distance_m: d, range_std_m, ..s.look });
            }
        }
        // candidates in a fixed order (the hash maps' order differs between processes)
        cands.sort_by_key(|c| (c.a.min(c.b), c.a.max(c.b)));
        let anchors: Vec<usize> = (0..poses.len()).filter(|&i| self.anchors.contains(&poses[i].id)).collect();
        let sel = select(poses.len(), &cands, &anchors, cfg);
        // this selection replaces the last one among these nodes (a leader selects per subgraph)
        for p in poses {
            for (other, s) in self.seen.get_mut(&p.id).into_iter().flatten() {
                s.selected &= !index.contains_key(other.as_str());
            }
        }
        let mut peers: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for &k in &sel.edges {
            let c = &cands[k];
            let (lo, hi) = ordered(&poses[c.a].id, &poses[c.b].id);
            if let Some(s) = self.seen.get_mut(lo).and_then(|m| m.get_mut(hi)) {
                s.selected = true;
            }
            peers.entry(poses[c.a].id.clone()).or_default().push(poses[c.b].id.clone());
            peers.entry(poses[c.b].id.clone()).or_default().push(poses[c.a].id.clone());
        }
        for p in peers.values_mut() {
            p.sort();
            p.dedup();
        }
        peers
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmloc::model::format::{RangeRecord, Record};
    use swarmloc::model::network::MeasurementDefaults;

    fn range(from: &str, to: &str, r: f64, angle: bool, std: f64) -> Record {
        Record::Range(RangeRecord {
            t: 0.0,
            from: from.into(),
            to: to.into(),
            range_m: r,
            range_std_m: Some(std),
            azimuth_rad: angle.then_some(0.0),
            elevation_rad: angle.then_some(0.0),
            angle_std_rad: angle.then_some(0.05),
            los: Some(true),
        })
    }

    fn pose(id: &str, x: f64, y: f64) -> WirePose {
        WirePose {
            id: id.into(),
            position: [x, y, 0.0],
            rotation: None,
            roll_pitch: None,
            std_m: None,
            subgraph: 0,
            anchored: false,
        }
    }

    #[test]
    fn the_book_selects_a_tree_of_the_best_links_among_placed_nodes_and_forgets_old_ones() {
        // a triangle a-b-c: a-b and b-c carry angles, a-c is range-only and noisier
        let recs = vec![
            range("a", "b", 3.0, true, 0.1),
            range("b", "c", 4.0, true, 0.1),
            range("a", "c", 5.0, false, 0.3),
            range("c", "d", 2.0, true, 0.1),
        ];
        let net = Network::from_records(&recs, &MeasurementDefaults::default());
        let mut book = LinkBook::default();
        book.learn(&net, 7);
        assert_eq!(book.len(), 4);
        let cfg = SelectionConfig { rigidify: false, ..SelectionConfig::default() };
        // d is not placed: its link is no candidate
        let poses = vec![pose("a", 0.0, 0.0), pose("b", 3.0, 0.0), pose("c", 3.0, 4.0)];
        let peers = book.select(&poses, &cfg, 1.0);
        assert_eq!(peers["a"], ["b"]);
        assert_eq!(peers["b"], ["a", "c"]);
        assert_eq!(peers["c"], ["b"]);
        assert!(!peers.contains_key("d"));
        // a newer look of a-c (now with angles, precise) takes its place in the tree
        let net2 = Network::from_records(&[range("a", "c", 5.0, true, 0.01)], &MeasurementDefaults::default());
        book.learn(&net2, 9);
        let peers = book.select(&poses, &cfg, 1.0);
        assert_eq!(peers["a"], ["b", "c"]);
        book.forget_before(8);
        assert_eq!(book.len(), 1);
        let peers = book.select(&poses, &cfg, 1.0);
        assert_eq!(peers["a"], ["c"]);
        assert!(!peers.contains_key("b"), "b's links were forgotten");
    }

    /// A link already selected keeps its place until another is better by more than the
    /// stickiness allows.
    #[test]
    fn a_selected_link_gives_way_only_to_a_clearly_better_one() {
        let learn = |book: &mut LinkBook, recs: &[Record], round| {
            book.learn(&Network::from_records(recs, &MeasurementDefaults::default()), round)
        };
        let cfg = SelectionConfig { rigidify: false, ..SelectionConfig::default() };
        let poses = vec![pose("a", 0.0, 0.0), pose("b", 3.0, 0.0), pose("c", 3.0, 4.0)];
        let (mut sticky, mut plain) = (LinkBook::default(), LinkBook::default());
        let first =
            [range("a", "b", 3.0, true, 0.1), range("b", "c", 4.0, true, 0.1), range("a", "c", 5.0, true, 0.105)];
        for book in [&mut sticky, &mut plain] {
            learn(book, &first, 1);
            assert_eq!(book.select(&poses, &cfg, 0.5)["b"], ["a", "c"]);
        }
        // a-c now 10 % better than b-c by area: only the book without stickiness switches
        learn(&mut sticky, &[range("a", "c", 5.0, true, 0.095)], 2);
        learn(&mut plain, &[range("a", "c", 5.0, true, 0.095)], 2);
        assert_eq!(sticky.select(&poses, &cfg, 0.5)["b"], ["a", "c"]);
        assert_eq!(plain.select(&poses, &cfg, 1.0)["b"], ["a"]);
        // four times better: the sticky book switches too
        learn(&mut sticky, &[range("a", "c", 5.0, true, 0.05)], 3);
        assert_eq!(sticky.select(&poses, &cfg, 0.5)["a"], ["b", "c"]);
    }
}
