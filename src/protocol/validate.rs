//! Every decoded message checked before a process acts on it: each value by the interchange
//! parser's own rules ([`crate::model::rules`]: finite, `range_m > 0`, σ ≥ 1e-6, angles in
//! their intervals, no self-loops), every id a valid key chunk, and per message type a cap on
//! its size and on the counts it carries. A message that breaks one is dropped whole and
//! counted by its cause ([`Invalid::cause`]); the decoder ([`super::wire::decode`]) runs this,
//! so no receiver sees an unchecked message.

use super::keys::check_chunk;
use super::leader_to_leader::FusedEdge;
use super::wire::{MeasBatch, Message, Plan, PoseTable, Schedule, SubgraphSolution, WirePose};
use crate::model::format::RecordErrorKind;
use crate::model::network::RangeReport;
use crate::model::rules;
use std::collections::HashSet;

/// Nodes a swarm may have: the size of a plan, a pose table or a subgraph solution.
pub const MAX_NODES: usize = 200_000;
/// Peers one node reports in one round, and peers a schedule names.
pub const MAX_PEERS: usize = 4_096;
/// Batches in one agent process's bundle.
pub const MAX_BUNDLE_BATCHES: usize = 4_096;
/// Subgraphs in a plan.
pub const MAX_SUBGRAPHS: usize = 4_096;

/// The largest encoding of each message type (bytes): a 1,000-node bundle of 30 peers each is
/// ~1.5 MiB, a 100,000-node pose table ~10 MiB.
pub fn max_bytes(m: &Message) -> usize {
    match m {
        Message::Measurements(_) | Message::Schedule(_) => 1 << 20,
        Message::MeasBundle(_) => 8 << 20,
        Message::Plan(_) | Message::Subgraph(_) | Message::Poses(_) => super::wire::MAX_MESSAGE_BYTES,
    }
}

/// Why a decoded message was refused: the message type, the field, and the rule it broke.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}.{field}: {reason}")]
pub struct Invalid {
    pub message: &'static str,
    pub field: &'static str,
    pub reason: String,
    cause: &'static str,
}

impl Invalid {
    /// `message.field: rule`, the key receivers count drops under (a bounded set: the fields
    /// and rules of this module).
    pub fn cause(&self) -> String {
        format!("{}.{}: {}", self.message, self.field, self.cause)
    }
}

type Check = Result<(), Invalid>;

struct Ctx(&'static str);

impl Ctx {
    fn fail(&self, field: &'static str, cause: &'static str, reason: String) -> Invalid {
        Invalid { message: self.0, field, reason, cause }
    }
    fn rule(&self, field: &'static str, r: Result<f64, RecordErrorKind>) -> Check {
        r.map(|_| ()).map_err(|e| self.fail(field, e.reason(), e.to_string()))
    }
    fn id(&self, field: &'static str, id: &str) -> Check {
        check_chunk("id", id).map_err(|e| self.fail(field, "bad id", e.to_string()))
    }
    fn at_most(&self, field: &'static str, n: usize, max: usize) -> Check {
        if n > max {
            return Err(self.fail(field, "too many", format!("{n} entries, at most {max}")));
        }
        Ok(())
    }
}

/// Checks `m`, whose encoding was `len` bytes long.
pub fn check(m: &Message, len: usize) -> Check {
    let name = match m {
        Message::Measurements(_) => "measurements",
        Message::MeasBundle(_) => "bundle",
        Message::Plan(_) => "plan",
        Message::Schedule(_) => "schedule",
        Message::Subgraph(_) => "subgraph",
        Message::Poses(_) => "poses",
    };
    let c = Ctx(name);
    if len > max_bytes(m) {
        return Err(c.fail("size", "too large", format!("{len} bytes, at most {}", max_bytes(m))));
    }
    match m {
        Message::Measurements(b) => batch(&c, b),
        Message::MeasBundle(bundle) => {
            c.id("host", &bundle.host)?;
            c.at_most("batches", bundle.batches.len(), MAX_BUNDLE_BATCHES)?;
            let mut seen = HashSet::new();
            for b in &bundle.batches {
                batch(&c, b)?;
                if !seen.insert(b.node.as_str()) {
                    return Err(c.fail("batches", "node twice", format!("node '{}' twice in one bundle", b.node)));
                }
            }
            Ok(())
        }
        Message::Plan(p) => plan(&c, p),
        Message::Schedule(s) => schedule(&c, s),
        Message::Subgraph(s) => solution(&c, s),
        Message::Poses(t) => table(&c, t),
    }
}

fn batch(c: &Ctx, b: &MeasBatch) -> Check {
    c.id("node", &b.node)?;
    c.rule("t", rules::finite(b.t))?;
    c.at_most("ranges", b.ranges.len(), MAX_PEERS)?;
    if let Some((roll, pitch)) = b.attitude {
        c.rule("attitude.roll", rules::azimuth(roll))?;
        c.rule("attitude.pitch", rules::elevation(pitch).map(|(v, _)| v))?;
    }
    if let Some((p, std_m)) = b.anchor {
        for v in p {
            c.rule("anchor.position", rules::coordinate(v))?;
        }
        if let Some(s) = std_m {
            c.rule("anchor.std_m", rules::anchor_std(s))?;
        }
    }
    for r in &b.ranges {
        c.id("ranges.to", &r.to)?;
        if r.to == b.node {
            return Err(c.fail("ranges.to", "from == to", format!("node '{}' ranges to itself", b.node)));
        }
        report(c, &r.report)?;
    }
    Ok(())
}

fn report(c: &Ctx, r: &RangeReport) -> Check {
    c.rule("range_m", rules::range_m(r.range_m))?;
    if let Some(s) = r.range_std_m {
        c.rule("range_std_m", rules::std(s))?;
    }
    if let Some(a) = r.azimuth_rad {
        c.rule("azimuth_rad", rules::azimuth(a))?;
    }
    if let Some(e) = r.elevation_rad {
        c.rule("elevation_rad", rules::elevation(e).map(|(v, _)| v))?;
    }
    if let Some(s) = r.angle_std_rad {
        c.rule("angle_std_rad", rules::std(s))?;
    }
    Ok(())
}

fn plan(c: &Ctx, p: &Plan) -> Check {
    c.id("term.leader", &p.term.leader)?;
    c.at_most("core", p.core.len(), MAX_SUBGRAPHS)?;
    if p.core.is_empty() {
        return Err(c.fail("core", "empty", "a plan of no subgraph".into()));
    }
    if p.halo.len() != p.core.len() {
        let why = format!("{} halos for {} cores", p.halo.len(), p.core.len());
        return Err(c.fail("halo", "halo and core differ in length", why));
    }
    let members: usize = p.core.iter().chain(&p.halo).map(Vec::len).sum();
    c.at_most("core", members, 2 * MAX_NODES)?;
    let mut owned = HashSet::new();
    for n in p.core.iter().flatten() {
        c.id("core", n)?;
        if !owned.insert(n.as_str()) {
            return Err(c.fail("core", "node in two cores", format!("node '{n}' in two cores")));
        }
    }
    for n in p.halo.iter().flatten() {
        c.id("halo", n)?;
    }
    Ok(())
}

fn schedule(c: &Ctx, s: &Schedule) -> Check {
    c.id("term.leader", &s.term.leader)?;
    c.id("node", &s.node)?;
    if let Some(peers) = &s.peers {
        c.at_most("peers", peers.len(), MAX_PEERS)?;
        for p in peers {
            c.id("peers", p)?;
        }
    }
    Ok(())
}

fn pose(c: &Ctx, p: &WirePose) -> Check {
    c.id("poses.id", &p.id)?;
    for v in p.position {
        c.rule("poses.position", rules::coordinate(v))?;
    }
    if let Some(q) = p.rotation {
        for v in q {
            c.rule("poses.rotation", rules::finite(v))?;
        }
        let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(c.fail("poses.rotation", "not a unit quaternion", format!("norm {n}")));
        }
    }
    if let Some((roll, pitch)) = p.roll_pitch {
        c.rule("poses.roll_pitch", rules::azimuth(roll))?;
        c.rule("poses.roll_pitch", rules::elevation(pitch).map(|(v, _)| v))?;
    }
    if let Some(s) = p.std_m {
        let non_negative =
            rules::finite(s).and_then(|s| if s < 0.0 { Err(RecordErrorKind::Negative(s)) } else { Ok(s) });
        c.rule("poses.std_m", non_negative)?;
    }
    Ok(())
}

fn poses(c: &Ctx, ps: &[WirePose]) -> Check {
    c.at_most("poses", ps.len(), MAX_NODES)?;
    ps.iter().try_for_each(|p| pose(c, p))
}

fn solution(c: &Ctx, s: &SubgraphSolution) -> Check {
    c.id("plan.leader", &s.plan.leader)?;
    c.id("leader", &s.leader)?;
    poses(c, &s.poses)?;
    c.at_most("critical", s.critical.len(), MAX_NODES)?;
    s.critical.iter().try_for_each(|e| fused_edge(c, e))?;
    c.at_most("silent", s.silent.len(), MAX_NODES)?;
    s.silent.iter().try_for_each(|n| c.id("silent", n))?;
    c.rule("round_latency_ms", rules::finite(s.round_latency_ms))?;
    if let Some(l) = &s.links {
        c.at_most("links.ids", l.ids.len(), MAX_NODES)?;
        c.at_most("links.pairs", l.pairs.len(), MAX_NODES * 64)?;
        l.ids.iter().try_for_each(|n| c.id("links.ids", n))?;
        let n = l.ids.len() as u32;
        if let Some(&(a, b)) = l.pairs.iter().find(|&&(a, b)| a >= n || b >= n || a == b) {
            let why = format!("pair ({a}, {b}) of {n} ids");
            return Err(c.fail("links.pairs", "not a link between two of its ids", why));
        }
    }
    if let Some(net) = &s.network {
        c.at_most("network.edges", net.edges.len(), MAX_NODES * 64)?;
        net.edges.iter().try_for_each(|e| fused_edge(c, e))?;
        c.at_most("network.anchors", net.anchors.len(), MAX_NODES)?;
        for (id, p, std) in &net.anchors {
            c.id("network.anchors", id)?;
            p.iter().try_for_each(|v| c.rule("network.anchors.position", rules::finite(*v)).map(|_| ()))?;
            let non_negative =
                rules::finite(*std).and_then(|s| if s < 0.0 { Err(RecordErrorKind::Negative(s)) } else { Ok(s) });
            c.rule("network.anchors.std_m", non_negative)?;
        }
        c.at_most("network.attitudes", net.attitudes.len(), MAX_NODES)?;
        for (id, roll, pitch) in &net.attitudes {
            c.id("network.attitudes", id)?;
            c.rule("network.attitudes.roll", rules::azimuth(*roll))?;
            c.rule("network.attitudes.pitch", rules::elevation(*pitch).map(|(v, _)| v))?;
        }
    }
    Ok(())
}

fn fused_edge(c: &Ctx, e: &FusedEdge) -> Check {
    c.id("critical.from", &e.from)?;
    c.id("critical.to", &e.to)?;
    if e.from == e.to {
        return Err(c.fail("critical.to", "self-loop", format!("'{}' linked to itself", e.from)));
    }
    c.rule("critical.range_m", rules::range_m(e.range_m))?;
    c.rule("critical.range_std_m", rules::std(e.range_std_m))?;
    for b in [e.bearing_from, e.bearing_to].into_iter().flatten() {
        c.rule("critical.bearing.std_rad", rules::std(b.std_rad))?;
        let n = b.u_body.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !n.is_finite() || (n - 1.0).abs() > 1e-6 {
            return Err(c.fail("critical.bearing.u_body", "not a unit vector", format!("norm {n}")));
        }
    }
    Ok(())
}

fn table(c: &Ctx, t: &PoseTable) -> Check {
    c.id("term.leader", &t.term.leader)?;
    c.rule("t", rules::finite(t.t))?;
    c.rule("round_latency_ms", rules::finite(t.round_latency_ms))?;
    c.at_most("lost", t.lost.len(), MAX_NODES)?;
    t.lost.iter().try_for_each(|n| c.id("lost", n))?;
    poses(c, &t.poses)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::wire::{MeasBundle, Term, WireRange};

    fn report(range_m: f64) -> RangeReport {
        RangeReport {
            range_m,
            range_std_m: Some(0.1),
            azimuth_rad: Some(0.2),
            elevation_rad: None,
            angle_std_rad: None,
            los: None,
        }
    }

    fn batch(node: &str, to: &str, range_m: f64) -> MeasBatch {
        MeasBatch {
            node: node.into(),
            round: 1,
            t: 0.05,
            sent_unix_us: 1,
            attitude: None,
            anchor: None,
            ranges: vec![WireRange { to: to.into(), report: report(range_m) }],
        }
    }

    fn cause(m: &Message) -> String {
        check(m, 10).unwrap_err().cause()
    }

    #[test]
    fn the_parser_rules_hold_on_the_wire() {
        assert_eq!(check(&Message::Measurements(batch("a", "b", 3.0)), 10), Ok(()));
        assert_eq!(cause(&Message::Measurements(batch("a", "b", f64::NAN))), "measurements.range_m: non-finite number");
        assert_eq!(cause(&Message::Measurements(batch("a", "b", -1.0))), "measurements.range_m: non-positive value");
        assert_eq!(cause(&Message::Measurements(batch("a", "a", 1.0))), "measurements.ranges.to: from == to");
        assert_eq!(cause(&Message::Measurements(batch("a/b", "c", 1.0))), "measurements.node: bad id");
        let mut b = batch("a", "b", 1.0);
        b.ranges[0].report.range_std_m = Some(1e-200);
        assert_eq!(cause(&Message::Measurements(b)), "measurements.range_std_m: value too small");
        let mut b = batch("a", "b", 1.0);
        b.anchor = Some(([0.0, f64::INFINITY, 0.0], None));
        assert_eq!(cause(&Message::Measurements(b)), "measurements.anchor.position: non-finite number");
        let twice = MeasBundle { host: "h".into(), batches: vec![batch("a", "b", 1.0), batch("a", "c", 1.0)] };
        assert_eq!(cause(&Message::MeasBundle(twice)), "bundle.batches: node twice");
    }

    #[test]
    fn a_plan_must_be_whole() {
        let term = Term { epoch: 1, leader: "l".into() };
        let p = |core: Vec<Vec<&str>>, halo: Vec<Vec<&str>>| {
            let v = |x: Vec<Vec<&str>>| x.into_iter().map(|c| c.into_iter().map(String::from).collect()).collect();
            Message::Plan(Plan { term: term.clone(), round: 1, core: v(core), halo: v(halo) })
        };
        assert_eq!(check(&p(vec![vec!["a", "b"]], vec![vec![]]), 10), Ok(()));
        assert_eq!(cause(&p(vec![vec!["a"], vec!["b"]], vec![vec![]])), "plan.halo: halo and core differ in length");
        assert_eq!(cause(&p(vec![vec!["a"], vec!["a"]], vec![vec![], vec![]])), "plan.core: node in two cores");
        assert_eq!(cause(&p(vec![], vec![])), "plan.core: empty");
    }

    #[test]
    fn poses_must_be_finite_and_messages_within_their_size() {
        let pose = WirePose {
            id: "a".into(),
            position: [0.0, f64::NAN, 0.0],
            rotation: None,
            roll_pitch: None,
            std_m: None,
            subgraph: 0,
            anchored: false,
        };
        let t = PoseTable {
            term: Term::default(),
            round: 1,
            t: 0.0,
            oldest_sent_unix_us: 0,
            published_unix_us: 0,
            poses: vec![pose.clone()],
            lost: vec![],
            round_latency_ms: 0.0,
            edges: 0,
        };
        let mut t = t;
        t.term.leader = "l".into();
        assert_eq!(cause(&Message::Poses(t.clone())), "poses.poses.position: non-finite number");
        t.poses[0].position[1] = 1.0;
        t.poses[0].rotation = Some([2.0, 0.0, 0.0, 0.0]);
        assert_eq!(cause(&Message::Poses(t.clone())), "poses.poses.rotation: not a unit quaternion");
        t.poses[0].rotation = Some([1.0, 0.0, 0.0, 0.0]);
        assert_eq!(check(&Message::Poses(t.clone()), 10), Ok(()));
        let m = Message::Measurements(batch("a", "b", 1.0));
        assert_eq!(check(&m, 2 << 20).unwrap_err().cause(), "measurements.size: too large");
    }
}
