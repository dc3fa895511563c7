//! What a leader lets in from the wire beyond the decoder's checks (see
//! `swarmloc::protocol::validate`): rounds read against its own clock ([`RoundClock`]), the
//! host that speaks for each node ([`Claims`]), and the nodes it forgets.
//!
//! Rounds come from each agent's wall clock. A round ahead of the leader's clock — an
//! attacker, or an agent whose clock jumped — would otherwise move the leader's newest round
//! with it: every real node would look silent, and every window would be empty of their
//! batches. A node whose rounds are at most [`AHEAD_ROUNDS`] ahead of the leader's clock and at
//! most `clock_window_ms` behind it (a leader busy solving takes batches late) is taken as it
//! is; one whose rounds are off by more, consistently while the clock advances (an agent whose
//! clock runs 2 s off), is re-stamped into the leader's rounds by that offset; a single batch
//! out of the window is refused.

use std::collections::HashMap;

/// Batches out of the window that must agree on one offset, and the leader's rounds they must
/// span, before a node's rounds are re-stamped by it.
const RESTAMP_AFTER_ROUNDS: i64 = 3;
/// How far ahead of the leader's clock a round may be (rounds): its batch was sent at the start
/// of its round, and clocks of one swarm agree to well under a round.
pub const AHEAD_ROUNDS: i64 = 2;

#[derive(Clone, Debug, Default)]
struct NodeClock {
    /// Local round = the node's round − offset.
    offset: i64,
    /// An offset batches out of the window agree on: (offset seen first, the leader's round
    /// then, the largest offset seen since — the batch that waited least).
    pending: Option<(i64, i64, i64)>,
}

/// The leader's rounds and each node's offset from them.
#[derive(Clone, Debug)]
pub struct RoundClock {
    period_us: i64,
    /// Start of round 0 in µs since the Unix epoch: configured, or the first batch's.
    epoch_us: Option<i64>,
    window_rounds: i64,
    nodes: HashMap<String, NodeClock>,
}

impl RoundClock {
    /// `epoch_unix_us` 0: learned from the first batch.
    pub fn new(period_ms: u64, epoch_unix_us: u64, window_ms: u64) -> Self {
        let period_ms = period_ms.max(1);
        Self {
            period_us: period_ms as i64 * 1000,
            epoch_us: (epoch_unix_us > 0).then_some(epoch_unix_us.min(i64::MAX as u64) as i64),
            window_rounds: (window_ms / period_ms).max(2) as i64,
            nodes: HashMap::new(),
        }
    }

    /// The leader's round at `now_us`.
    pub fn round_at(&self, now_us: u64) -> Option<i64> {
        let e = self.epoch_us?;
        Some((now_us.min(i64::MAX as u64) as i64 - e).div_euclid(self.period_us))
    }

    /// The leader's round for a batch of `node` numbered `round` that arrived at `now_us`, or
    /// why it is refused.
    pub fn admit(&mut self, node: &str, round: u64, now_us: u64) -> Result<u64, &'static str> {
        let round = round.min(i64::MAX as u64 / 2) as i64;
        let now = now_us.min(i64::MAX as u64) as i64;
        let epoch = *self.epoch_us.get_or_insert(now.saturating_sub(round.saturating_mul(self.period_us)));
        let clock = (now.saturating_sub(epoch)).div_euclid(self.period_us);
        let w = self.window_rounds;
        let n = self.nodes.entry(node.to_string()).or_default();
        let local = round.saturating_sub(n.offset);
        let within = |d: i64| (-w..=AHEAD_ROUNDS).contains(&d);
        if within(local - clock) {
            n.pending = None;
            return u64::try_from(local).map_err(|_| "round before the swarm's epoch");
        }
        // out of the window: a clock that is off agrees on one offset while the leader's clock
        // advances; a burst of queued batches, or one forged round, does not
        let seen = round.saturating_sub(clock);
        match n.pending {
            Some((first, since, best)) if (seen - first).abs() <= 1 => {
                let best = best.max(seen);
                if clock - since >= RESTAMP_AFTER_ROUNDS {
                    // an offset within the window is no offset (lag, not a clock)
                    n.offset = if within(best) { 0 } else { best };
                    n.pending = None;
                    tracing::warn!(node, offset_rounds = n.offset, "node's rounds re-stamped to the leader's clock");
                    return u64::try_from(round.saturating_sub(n.offset)).map_err(|_| "round before the swarm's epoch");
                }
                n.pending = Some((first, since, best));
            }
            _ => n.pending = Some((seen, clock, seen)),
        }
        Err(if local > clock { "round ahead of the leader's clock" } else { "round behind the leader's clock" })
    }

    pub fn forget(&mut self, node: &str) {
        self.nodes.remove(node);
    }
}

/// Who may publish measurements, as the transport's receive threads see it before they decode
/// a message (see [`Senders::admits`]): the nodes that hold a token and the hosts that declared
/// a token for each node their bundles carry. Shared between the leader's state machine, which
/// keeps it, and those threads.
#[derive(Debug, Default)]
pub struct Senders {
    pub tokens: std::collections::HashSet<String>,
    /// The host whose bundles may carry each node (its `alive/host/<host>/<node>` token; with
    /// access control, only a host whose certificate names the node can declare it).
    hosted: HashMap<String, String>,
    /// Nodes each host holds a token for.
    host_nodes: HashMap<String, usize>,
    pub claims: Claims,
}

impl Senders {
    /// Whether a message on `…/meas/<chunk>` is worth decoding: `chunk` is a node with a token
    /// (single batches) or a host with a token for some node (bundles). A bundle of thousands of
    /// made-up nodes under a stranger's host is dropped before it costs a decode.
    pub fn admits(&self, chunk: &str) -> bool {
        self.tokens.contains(chunk) || self.host_nodes.contains_key(chunk)
    }

    /// A host token `<host>/<node>` appeared or went away.
    pub fn on_hosted(&mut self, host: &str, node: &str, alive: bool) {
        if alive {
            if self.hosted.get(node).is_some_and(|h| h == host) {
                return;
            }
            self.drop_hosted(node);
            self.hosted.insert(node.to_string(), host.to_string());
            *self.host_nodes.entry(host.to_string()).or_insert(0) += 1;
        } else if self.hosted.get(node).is_some_and(|h| h == host) {
            self.drop_hosted(node);
        }
    }

    fn drop_hosted(&mut self, node: &str) {
        if let Some(h) = self.hosted.remove(node) {
            if let Some(n) = self.host_nodes.get_mut(&h) {
                *n -= 1;
                if *n == 0 {
                    self.host_nodes.remove(&h);
                }
            }
        }
    }

    /// Whether a bundle of `host` may carry `node`: the host holds a token for it.
    pub fn hosts(&self, host: &str, node: &str) -> bool {
        self.hosted.get(node).is_some_and(|h| h == host)
    }
}

/// Which agent process (its bundle's host, or the node itself for single batches) speaks for
/// each node: the first to do so, until the node goes silent.
#[derive(Clone, Debug, Default)]
pub struct Claims {
    host: HashMap<String, (String, u64)>,
}

impl Claims {
    /// Whether `host` may speak for `node` in `round` (local rounds); a claim lapses after
    /// `lapse_rounds` without a batch.
    pub fn allow(&mut self, node: &str, host: &str, round: u64, lapse_rounds: u64) -> bool {
        match self.host.get_mut(node) {
            Some((h, last)) if h == host => {
                *last = (*last).max(round);
                true
            }
            Some((_, last)) if last.saturating_add(lapse_rounds) >= round => false,
            _ => {
                self.host.insert(node.to_string(), (host.to_string(), round));
                true
            }
        }
    }

    pub fn forget(&mut self, node: &str) {
        self.host.remove(node);
    }

    pub fn host_of(&self, node: &str) -> Option<&str> {
        self.host.get(node).map(|(h, _)| h.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P: u64 = 50_000;

    #[test]
    fn rounds_near_the_clock_pass_far_ones_are_refused_and_an_offset_clock_is_restamped() {
        let mut c = RoundClock::new(50, 1_000_000, 1000);
        let at = |r: u64| 1_000_000 + r * P + 3_000;
        assert_eq!(c.admit("a", 10, at(10)), Ok(10));
        assert_eq!(c.admit("a", 11, at(14)), Ok(11), "a leader late by a few rounds");
        assert!(c.admit("a", 20, at(15)).is_err(), "five rounds ahead of the clock");
        // one forged round far ahead: refused, and it does not move the node's rounds
        assert!(c.admit("a", u64::MAX, at(15)).is_err());
        assert_eq!(c.admit("a", 16, at(16)), Ok(16));
        // an agent 2 s ahead (40 rounds): refused until it has agreed for a few rounds, then
        // re-stamped into the leader's rounds
        let mut got = Vec::new();
        for r in 20..30 {
            got.push(c.admit("b", r + 40, at(r)));
        }
        assert!(got[..3].iter().all(Result::is_err), "{got:?}");
        assert_eq!(got[9], Ok(29), "{got:?}");
        // a burst of queued batches handled at one instant is lag, not an offset
        for r in 40..80 {
            let _ = c.admit("c", r, at(100));
        }
        assert_eq!(c.admit("c", 101, at(101)), Ok(101));
    }

    #[test]
    fn a_node_has_one_host_until_it_goes_silent() {
        let mut c = Claims::default();
        assert!(c.allow("n1", "host-n1", 5, 20));
        assert!(!c.allow("n1", "host-evil", 6, 20));
        assert!(c.allow("n1", "host-n1", 7, 20));
        assert!(c.allow("n1", "host-new", 40, 20), "the first host went silent");
        assert_eq!(c.host_of("n1"), Some("host-new"), "host-new speaks for n1, host-n1 no more");
    }

    #[test]
    fn only_known_senders_are_decoded() {
        let mut s = Senders::default();
        s.tokens.extend(["n1".to_string(), "n2".to_string(), "n3".to_string()]);
        assert!(s.admits("n1"), "a node with a token");
        assert!(!s.admits("ghost7") && !s.admits("host-ghost7") && !s.admits("host-n1"));
        s.on_hosted("host-n2", "n2", true);
        s.on_hosted("host-n2", "n3", true);
        assert!(s.admits("host-n2") && s.hosts("host-n2", "n3") && !s.hosts("host-n2", "n1"));
        // a later host token for a node moves it; the old host's going away does not unbind it
        s.on_hosted("host-x", "n3", true);
        s.on_hosted("host-n2", "n3", false);
        assert!(s.hosts("host-x", "n3") && !s.hosts("host-n2", "n3"));
        s.on_hosted("host-n2", "n2", false);
        assert!(!s.admits("host-n2"), "no node left under host-n2");
        assert!(s.admits("host-x"));
    }
}
