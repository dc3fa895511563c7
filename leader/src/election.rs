//! Which leader aggregates (the lowest live id), its term, and the plan it issues: the
//! partition of the swarm into subgraphs.

use crate::core::*;
use crate::partition::*;
use crate::Output;
use std::collections::{BTreeSet, HashMap, HashSet};
use std::sync::Arc;
use swarmloc::protocol::wire::{Message, Plan, Term};

impl LeaderCore {
    /// Progress, not liveness: an elected aggregator other than this process that publishes no
    /// table for `stalled_aggregator_ms` after tables have come (stopped, or hung) is passed
    /// over, and the next leader takes over.
    fn watch_aggregator(&mut self, now_us: u64) {
        let Some(agg) = self.elected().cloned() else { return };
        if agg == self.id {
            self.awaited = None;
            return;
        }
        let since = match &self.awaited {
            Some((a, t)) if *a == agg => *t,
            _ => {
                self.awaited = Some((agg, now_us));
                return;
            }
        };
        let tables_came = self.prior_term.epoch > 0;
        if tables_came && now_us > since.saturating_add(self.cfg.stalled_aggregator_ms * 1000) {
            tracing::warn!(aggregator = %agg, silent_ms = (now_us - since) / 1000, "aggregator alive but publishing no table: passed over");
            self.passed_over.insert(agg);
            self.awaited = None;
        }
    }

    /// The nodes and links the aggregator knows of: those it hears itself (its own subgraphs,
    /// the nodes no plan names, and before a plan everyone) and those the other subgraphs'
    /// leaders last reported (see `links_every_solves`); ids sorted, links as index pairs.
    pub(crate) fn swarm_links(&self) -> (Vec<String>, BTreeSet<(usize, usize)>) {
        let (own_ids, own_pairs) = self.window.links_seen();
        let mut ids: Vec<String> = own_ids.iter().map(|s| s.to_string()).collect();
        for l in self.reported_links.values() {
            ids.extend(l.ids.iter().cloned());
        }
        ids.sort();
        ids.dedup();
        let index: HashMap<&str, usize> = ids.iter().enumerate().map(|(i, s)| (s.as_str(), i)).collect();
        let mut pairs = BTreeSet::new();
        let mut add = |a: &str, b: &str| {
            if let (Some(&i), Some(&j)) = (index.get(a), index.get(b)) {
                pairs.insert((i.min(j), i.max(j)));
            }
        };
        for &(a, b) in &own_pairs {
            add(own_ids[a], own_ids[b]);
        }
        for l in self.reported_links.values() {
            for &(a, b) in &l.pairs {
                add(&l.ids[a as usize], &l.ids[b as usize]);
            }
        }
        (ids, pairs)
    }

    /// Aggregator election and the plan.
    pub(crate) fn elect(&mut self, now_us: u64, out: &mut Vec<Output>) {
        self.watch_aggregator(now_us);
        // an aggregator that another now outranks by id goes on until that one issues a newer
        // term (see `accept_plan`): one that just (re)started listens first, and the tables
        // it learns the epoch from must not stop meanwhile
        if !self.is_aggregator() && self.aggregating.is_none() {
            return;
        }
        if self.reassert && self.aggregating.take().is_some() {
            tracing::warn!(id = %self.id, "a term in this aggregator's name that it did not issue: issuing a newer one");
        }
        self.reassert = false;
        if self.aggregating.is_none() {
            // a process that just started listens first: leaders started together see each
            // other's tokens before one of them issues a term (each would otherwise take one,
            // and plan for the leaders it knew), and a restarted aggregator learns the swarm's
            // epoch from the others' tables
            if self.started_us.is_some_and(|s| now_us < s.saturating_add(self.cfg.join_ms * 1000)) {
                return;
            }
            self.max_epoch = self.max_epoch.saturating_add(1);
            let term = Term { epoch: self.max_epoch, leader: self.id.clone() };
            tracing::info!(id = %self.id, epoch = term.epoch, "elected aggregator");
            self.counters.takeovers += 1;
            self.solutions.clear();
            // keep the partition of the previous aggregator: its subgraphs are re-served
            if let Some(p) = self.plan.as_mut().map(Arc::make_mut) {
                p.term = term.clone();
                p.round = self.newest_round;
            }
            self.aggregating = Some(term);
            if let Some(p) = self.plan.as_deref() {
                let msg = Message::Plan(p.clone());
                self.publish(self.keys.plan(), &msg, out);
                self.plan_published_round = self.newest_round;
                self.counters.plans += 1;
            }
        }
        let Some(term) = self.aggregating.clone() else { return };
        if self.republish_plan && self.plan_published_round < self.newest_round {
            self.republish_plan = false;
            if let Some(p) = self.plan.as_deref() {
                self.publish(self.keys.plan(), &Message::Plan(p.clone()), out);
                self.plan_published_round = self.newest_round;
                self.counters.plans += 1;
            }
        }
        // a (re)plan once a round has been collected, or when unplanned nodes appear. Any
        // round of the last few counts: a leader busy solving takes each round's first batch
        // in just before it ticks, so the newest round has always "just arrived" — waiting for
        // it would never replan a saturated leader (late nodes left unplanned, measuring every
        // peer in every round)
        let collected = self.first_seen.values().any(|&t| now_us >= t.saturating_add(self.cfg.collect_ms * 1000));
        if !collected {
            return;
        }
        // a plan once no new node has appeared for `settle_rounds` (agents start at different
        // moments), later ones at most every `replan_every_rounds` (a joining node waits until
        // then; the aggregator's refinement places it meanwhile)
        let settled = self.newest_round >= self.last_new_node_round.saturating_add(self.cfg.settle_rounds);
        let replan_due = settled
            && match &self.plan {
                None => true,
                Some(p) => self.newest_round >= p.round.saturating_add(self.cfg.replan_every_rounds),
            };
        let unplanned = if replan_due {
            let planned: HashSet<&str> =
                self.plan.iter().flat_map(|p| p.core.iter().flatten()).map(String::as_str).collect();
            self.window.heard().filter(|n| !planned.contains(n)).count()
        } else {
            0
        };
        // ...or when more leaders serve than the plan has subgraphs (it was made before they
        // joined): the idle ones take a part
        let idle = replan_due
            && self.cfg.subgraphs == 0
            && self.plan.as_ref().is_some_and(|p| self.serving_leaders().count() > p.core.len());
        if unplanned > 0 || idle {
            let k = if self.cfg.subgraphs > 0 { self.cfg.subgraphs } else { self.leaders.len() };
            let (names, links) = self.swarm_links();
            let names: Vec<&str> = names.iter().map(String::as_str).collect();
            let (core, halo) = partition(&names, &links, k.max(1));
            tracing::info!(subgraphs = core.len(), nodes = names.len(), unplanned, idle, "new plan");
            self.plan = Some(Arc::new(Plan { term, round: self.newest_round, core, halo }));
            self.solutions.clear();
            self.basins.clear();
            self.reported_networks.clear();
            self.map_basin = Default::default();
        } else if self.newest_round < self.plan_published_round.saturating_add(self.cfg.replan_every_rounds) {
            return;
        }
        self.plan_published_round = self.newest_round;
        if let Some(p) = &self.plan {
            self.publish(self.keys.plan(), &Message::Plan((**p).clone()), out);
            self.counters.plans += 1;
        }
    }
}
