//! A leader's measurement window: each node's batches of the last few rounds, held in the
//! shape a solve consumes. When a batch arrives its names are interned and each report is
//! prepared ([`PreparedReport`]: weights, field-of-view check, direction vector), so building
//! the network of a subgraph — every round, over every batch of the window — neither hashes
//! names nor repeats the trigonometry.

use std::collections::{BTreeSet, HashMap, VecDeque};
use swarmloc::model::geometry::Vec3;
use swarmloc::model::network::{Anchor, MeasurementDefaults, Network, NetworkBuilder, PreparedReport};
use swarmloc::protocol::wire::MeasBatch;

/// One accepted batch (see [`MeasBatch`]), its peers interned.
#[derive(Clone, Debug)]
pub struct Stored {
    pub round: u64,
    pub t: f64,
    pub sent_unix_us: u64,
    pub attitude: Option<(f64, f64)>,
    pub anchor: Option<([f64; 3], Option<f64>)>,
    ranges: Vec<(u32, PreparedReport)>,
}

/// What [`MeasWindow::push`] did with a batch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Intake {
    /// The node's first batch.
    NewNode,
    Accepted,
    /// Not newer than the node's newest batch: dropped.
    Stale,
}

#[derive(Debug, Default)]
pub struct MeasWindow {
    /// Batches kept per node.
    rounds: usize,
    /// What the reports are prepared with (the solves' measurement settings).
    defaults: MeasurementDefaults,
    names: Vec<String>,
    index: HashMap<String, u32>,
    /// Per interned name, oldest first; empty for a name seen only as a peer.
    batches: Vec<VecDeque<Stored>>,
    heard: usize,
}

impl MeasWindow {
    pub fn new(rounds: usize, defaults: MeasurementDefaults) -> Self {
        Self { rounds: rounds.max(1), defaults, ..Self::default() }
    }

    fn intern(&mut self, id: &str) -> u32 {
        if let Some(&i) = self.index.get(id) {
            return i;
        }
        let i = self.names.len() as u32;
        self.names.push(id.to_string());
        self.index.insert(id.to_string(), i);
        self.batches.push(VecDeque::new());
        i
    }

    /// Keeps `b` as its node's newest batch (the oldest beyond the window go).
    pub fn push(&mut self, b: &MeasBatch) -> Intake {
        let node = self.intern(&b.node) as usize;
        if self.batches[node].back().is_some_and(|old| old.round >= b.round) {
            return Intake::Stale;
        }
        let ranges =
            b.ranges.iter().map(|r| (self.intern(&r.to), PreparedReport::new(&r.report, &self.defaults))).collect();
        let h = &mut self.batches[node];
        let new = h.is_empty();
        h.push_back(Stored {
            round: b.round,
            t: b.t,
            sent_unix_us: b.sent_unix_us,
            attitude: b.attitude,
            anchor: b.anchor,
            ranges,
        });
        while h.len() > self.rounds {
            h.pop_front();
        }
        if new {
            self.heard += 1;
            Intake::NewNode
        } else {
            Intake::Accepted
        }
    }

    /// Nodes heard from.
    pub fn heard_count(&self) -> usize {
        self.heard
    }

    /// The nodes heard from whose newest batch is older than `round`.
    pub fn quiet_since(&self, round: u64) -> Vec<String> {
        self.names
            .iter()
            .zip(&self.batches)
            .filter(|(_, h)| h.back().is_some_and(|b| b.round < round))
            .map(|(n, _)| n.clone())
            .collect()
    }

    /// Forgets `gone`: their batches, their names, and their reports in other nodes' batches.
    pub fn forget(&mut self, gone: &std::collections::HashSet<String>) {
        if gone.is_empty() {
            return;
        }
        let old_names = std::mem::take(&mut self.names);
        let old_batches = std::mem::take(&mut self.batches);
        self.index.clear();
        let mut map = vec![u32::MAX; old_names.len()];
        for (i, n) in old_names.into_iter().enumerate() {
            if !gone.contains(&n) {
                map[i] = self.names.len() as u32;
                self.index.insert(n.clone(), self.names.len() as u32);
                self.names.push(n);
            }
        }
        for (i, mut h) in old_batches.into_iter().enumerate() {
            if map[i] == u32::MAX {
                continue;
            }
            for b in &mut h {
                b.ranges.retain_mut(|(peer, _)| {
                    *peer = map[*peer as usize];
                    *peer != u32::MAX
                });
            }
            self.batches.push(h);
        }
        self.heard = self.batches.iter().filter(|h| !h.is_empty()).count();
    }

    /// Whether no batch was accepted yet.
    pub fn is_empty(&self) -> bool {
        self.heard == 0
    }

    /// The newest batch of `node`.
    pub fn newest(&self, node: &str) -> Option<&Stored> {
        self.batches[*self.index.get(node)? as usize].back()
    }

    /// The nodes heard from, in no particular order.
    pub fn heard(&self) -> impl Iterator<Item = &str> + '_ {
        self.names.iter().zip(&self.batches).filter(|(_, h)| !h.is_empty()).map(|(n, _)| n.as_str())
    }

    /// The nodes heard from, sorted.
    pub fn heard_sorted(&self) -> Vec<String> {
        let mut v: Vec<String> = self.heard().map(str::to_string).collect();
        v.sort();
        v
    }

    /// The newest batch of every node heard from.
    pub fn newest_batches(&self) -> impl Iterator<Item = &Stored> + '_ {
        self.batches.iter().filter_map(VecDeque::back)
    }

    /// The nodes heard from (sorted) and the undirected links between them that one batch per
    /// node reports — `pick` chooses it (or none) — as index pairs into those names.
    pub fn links(&self, pick: impl Fn(&VecDeque<Stored>) -> Option<&Stored>) -> (Vec<&str>, BTreeSet<(usize, usize)>) {
        self.links_of(|h| pick(h).into_iter().collect())
    }

    /// [`Self::links`] over every batch the window holds: the links measured in any of its
    /// rounds (between full rounds, a round measures only the selected edges).
    pub fn links_seen(&self) -> (Vec<&str>, BTreeSet<(usize, usize)>) {
        self.links_of(|h| h.iter().collect())
    }

    fn links_of(&self, pick: impl Fn(&VecDeque<Stored>) -> Vec<&Stored>) -> (Vec<&str>, BTreeSet<(usize, usize)>) {
        let mut order: Vec<u32> =
            (0..self.names.len() as u32).filter(|&i| !self.batches[i as usize].is_empty()).collect();
        order.sort_by(|&a, &b| self.names[a as usize].cmp(&self.names[b as usize]));
        let mut pos = vec![usize::MAX; self.names.len()];
        for (k, &i) in order.iter().enumerate() {
            pos[i as usize] = k;
        }
        let mut pairs = BTreeSet::new();
        for &i in &order {
            let a = pos[i as usize];
            for b in pick(&self.batches[i as usize]) {
                for &(peer, _) in &b.ranges {
                    let c = pos[peer as usize];
                    if c != usize::MAX && c != a {
                        pairs.insert((a.min(c), a.max(c)));
                    }
                }
            }
        }
        (order.iter().map(|&i| self.names[i as usize].as_str()).collect(), pairs)
    }

    /// The network of `members`' batches since round `from` (ranges between members only; each
    /// member's newest batch gives its anchor and attitude), and the earliest publication time
    /// of the newest round's batches (latency counts the newest round: a silent node's old
    /// batch is not news; 0 when there is none). Nodes are indexed in order of first sight, as
    /// [`Network::from_records`] indexes the same batches turned into records; the settings are
    /// the window's.
    pub fn network(&self, members: &[String], from: u64) -> (Network, u64) {
        // interned name → member position
        let mut member = vec![usize::MAX; self.names.len()];
        for (k, m) in members.iter().enumerate() {
            if let Some(&i) = self.index.get(m) {
                member[i as usize] = k;
            }
        }
        // member → network index, given on first sight
        let mut slot: Vec<Option<usize>> = vec![None; members.len()];
        let mut b = NetworkBuilder::new(&self.defaults);
        let mut node = |b: &mut NetworkBuilder, k: usize| *slot[k].get_or_insert_with(|| b.node(&members[k]));
        let history = |m: &String| self.index.get(m).map(|&i| &self.batches[i as usize]);
        let newest = members.iter().filter_map(|m| history(m)?.back()).map(|x| x.round).max().unwrap_or(0);
        let mut oldest = u64::MAX;
        for (k, m) in members.iter().enumerate() {
            let Some(h) = history(m) else { continue };
            let Some(head) = h.back() else { continue };
            if head.round == newest {
                oldest = oldest.min(head.sent_unix_us);
            }
            if let Some(([x, y, z], std_m)) = head.anchor {
                let i = node(&mut b, k);
                b.anchor(i, Anchor { position: Vec3::new(x, y, z), std_m: std_m.unwrap_or(0.0) });
            }
            if let Some((roll, pitch)) = head.attitude {
                let i = node(&mut b, k);
                b.attitude(i, roll, pitch, None);
            }
            for (peer, r) in h.iter().filter(|x| x.round >= from).flat_map(|x| &x.ranges) {
                let p = member[*peer as usize];
                if p == usize::MAX {
                    continue;
                }
                let i = node(&mut b, k);
                let j = node(&mut b, p);
                b.add(i, j, r);
            }
        }
        (b.finish(), if oldest == u64::MAX { 0 } else { oldest })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarmloc::model::format::Record;
    use swarmloc::model::network::RangeReport;
    use swarmloc::protocol::wire::WireRange;

    fn batch(node: &str, round: u64, peers: &[(&str, f64)]) -> MeasBatch {
        MeasBatch {
            node: node.into(),
            round,
            t: round as f64 * 0.05,
            sent_unix_us: 1_000 + round,
            attitude: Some((0.01, -0.02)),
            anchor: (node == "a").then_some(([1.0, 2.0, 3.0], None)),
            ranges: peers
                .iter()
                .map(|&(to, r)| WireRange {
                    to: to.into(),
                    report: RangeReport {
                        range_m: r,
                        range_std_m: Some(0.1),
                        // c's array sees b outside its field of view: a wrong angle, dropped
                        azimuth_rad: Some(if node == "c" { 1.2 } else { 0.2 }),
                        elevation_rad: Some(-0.1),
                        angle_std_rad: None,
                        los: Some(true),
                    },
                })
                .collect(),
        }
    }

    /// The window's network is the network of the same batches as interchange records,
    /// restricted to the members and the window's rounds.
    #[test]
    fn the_window_network_is_that_of_its_batches_as_records() {
        let mut w = MeasWindow::new(3, MeasurementDefaults::default());
        let mut kept: Vec<MeasBatch> = Vec::new();
        for round in 0..5 {
            for b in [
                batch("a", round, &[("b", 5.0 + round as f64 * 0.01), ("c", 7.0), ("x", 1.0)]),
                batch("b", round, &[("a", 5.02), ("c", 4.0)]),
                batch("c", round, &[("b", 4.01)]),
            ] {
                assert_eq!(w.push(&b), if round == 0 { Intake::NewNode } else { Intake::Accepted });
                kept.push(b);
            }
        }
        assert_eq!(w.push(&batch("a", 4, &[])), Intake::Stale, "not newer than the newest");
        let members: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
        let from = 3;
        let (net, oldest) = w.network(&members, from);
        assert_eq!(oldest, 1_004, "the newest round's publication time");
        // the same as records: each member's newest header, then its ranges to members
        let mut recs = Vec::new();
        for m in &members {
            let mine: Vec<&MeasBatch> = kept.iter().filter(|b| &b.node == m && b.round >= 2).collect();
            let newest = mine.last().unwrap();
            let mut head = newest.records();
            head.retain(|r| !matches!(r, Record::Range(_)));
            recs.extend(head);
            for b in mine.iter().filter(|b| b.round >= from) {
                recs.extend(b.records().into_iter().filter(|r| match r {
                    Record::Range(x) => members.contains(&x.to),
                    _ => false,
                }));
            }
        }
        let expected = Network::from_records(&recs, &MeasurementDefaults::default());
        assert_eq!(net.ids, expected.ids);
        assert_eq!(net.edges, expected.edges);
        assert_eq!(net.anchors, expected.anchors);
        assert_eq!(net.attitude, expected.attitude);
        assert_eq!(net.stats, expected.stats);
        assert_eq!(net.stats.angles_outside_fov, 2, "c's two reports in the rounds used");
        assert_eq!(net.edges.iter().map(|e| e.reports).sum::<usize>(), 2 * 5, "rounds 3 and 4, x left out");
        let (names, links) = w.links(VecDeque::back);
        assert_eq!(names, ["a", "b", "c"]);
        assert_eq!(links.into_iter().collect::<Vec<_>>(), [(0, 1), (0, 2), (1, 2)], "x was never heard from");
    }
}
