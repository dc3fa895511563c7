//! After each solve, the peers each node of the subgraph is to measure (Locate3D's Algorithm 1
//! over the links seen, see [`crate::links`]) sent as schedules.

use crate::core::*;
use crate::solving::*;
use crate::Output;
use swarmloc::protocol::wire::{Message, Plan, Schedule};

impl LeaderCore {
    /// The next round's edges of each subgraph just solved (Algorithm 1 over what the links
    /// showed, see [`crate::links`]), sent to its nodes as schedules.
    pub(crate) fn select_edges(&mut self, solved: Vec<Solved>, out: &mut Vec<Output>) {
        let Some(plan) = self.plan.clone() else { return };
        if solved.is_empty() {
            return;
        }
        // a restarted agent, or a lost message, gets its schedule back
        if self.newest_round >= self.schedules_resent_round.saturating_add(self.cfg.replan_every_rounds.max(1)) {
            self.schedules_resent_round = self.newest_round;
            self.scheduled.clear();
        }
        let memory = self.cfg.link_memory_rounds.max(1);
        self.links.forget_before(self.newest_round.saturating_sub(memory));
        for s in solved {
            self.links.learn(&s.net, s.round);
            let peers = self.links.select(&s.poses, &self.cfg.selection, self.cfg.selection_stickiness);
            for node in plan.core.get(s.subgraph as usize).into_iter().flatten() {
                self.send_schedule(&plan, node, peers.get(node), out);
            }
        }
    }

    /// Sends `node` its peers (`None`: every peer it reaches) unless it has them already.
    pub(crate) fn send_schedule(
        &mut self,
        plan: &Plan,
        node: &str,
        peers: Option<&Vec<String>>,
        out: &mut Vec<Output>,
    ) {
        if self.scheduled.get(node).is_some_and(|sent| sent.as_ref() == peers) {
            return;
        }
        let peers = peers.cloned();
        let s = Schedule {
            term: plan.term.clone(),
            round: self.newest_round.saturating_add(1),
            node: node.to_string(),
            peers: peers.clone(),
            full_every_rounds: self.cfg.full_round_every,
        };
        self.publish(self.keys.schedule(node), &Message::Schedule(s), out);
        self.counters.schedules += 1;
        self.scheduled.insert(node.to_string(), peers);
    }
}
