//! Messages between agents, leaders and the aggregator: versioned serde types encoded with
//! bincode 2 (standard config, size-limited).
//!
//! Every message starts with a [`Header`] (`magic`, `version`). A message whose header is
//! wrong, whose version is unknown, whose body does not decode, or whose values break the
//! rules of [`super::validate`] is rejected with a [`WireError`]; receivers drop and count it
//! by cause ([`WireStats`]), never crash. Bytes left over
//! after a body are counted too (a newer writer that appended fields). Fields are only ever
//! appended, and a change of meaning is a new version.

pub use super::agent_to_leader::{MeasBatch, MeasBundle, WireRange};
pub use super::leader_to_agent::Schedule;
pub use super::leader_to_leader::{Plan, SubgraphSolution, Term};
pub use super::poses::{PoseTable, WirePose};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// "SLOC".
pub const MAGIC: u32 = 0x534C_4F43;
pub const VERSION: u16 = 1;
/// The largest message a receiver accepts (a 100,000-node pose table, ~10 MiB, fits); each
/// type has its own smaller cap ([`super::validate::max_bytes`]), and zenoh sessions drop larger
/// messages before they are reassembled (`transport/link/rx/max_message_size`).
pub const MAX_MESSAGE_BYTES: usize = 16 << 20;

fn config() -> impl bincode::config::Config {
    bincode::config::standard().with_limit::<MAX_MESSAGE_BYTES>()
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Header {
    pub magic: u32,
    pub version: u16,
}

/// Every message on the wire.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum Message {
    Measurements(MeasBatch),
    Plan(Plan),
    Schedule(Schedule),
    Subgraph(Box<SubgraphSolution>),
    Poses(PoseTable),
    /// Appended: the batches of one round of every node an agent process hosts, in one
    /// message (a process simulating many nodes would otherwise publish one per node).
    MeasBundle(MeasBundle),
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum WireError {
    #[error("not a swarmloc message (bad header)")]
    BadHeader,
    #[error("unknown message version {0} (this build reads version {VERSION})")]
    UnknownVersion(u16),
    #[error("malformed message: {0}")]
    Malformed(String),
    #[error("invalid message: {0}")]
    Invalid(super::validate::Invalid),
    /// Not decoded: the receiver does not take messages on this key from this sender (see
    /// `transport::Gate`).
    #[error("not decoded: no known sender publishes on this key")]
    NotAdmitted,
}

pub fn encode(msg: &Message) -> Vec<u8> {
    let mut out = bincode::serde::encode_to_vec(Header { magic: MAGIC, version: VERSION }, config())
        .expect("encoding a header cannot fail");
    out.extend(bincode::serde::encode_to_vec(msg, config()).expect("encoding plain data cannot fail"));
    out
}

/// The bytes `batch` takes inside a message (a bundle's share of it), counted without
/// encoding it: what a leader's inbound traffic is compared with.
pub fn batch_len(batch: &MeasBatch) -> usize {
    let mut w = bincode::enc::write::SizeWriter::default();
    match bincode::serde::encode_into_writer(batch, &mut w, config()) {
        Ok(()) => w.bytes_written,
        Err(_) => 0,
    }
}

/// Decodes a message; `Ok((msg, extra))` with `extra` bytes left over after the body.
pub fn decode(bytes: &[u8]) -> Result<(Message, usize), WireError> {
    let (h, used): (Header, usize) =
        bincode::serde::decode_from_slice(bytes, config()).map_err(|_| WireError::BadHeader)?;
    if h.magic != MAGIC {
        return Err(WireError::BadHeader);
    }
    if h.version != VERSION {
        return Err(WireError::UnknownVersion(h.version));
    }
    let (m, body): (Message, usize) =
        bincode::serde::decode_from_slice(&bytes[used..], config()).map_err(|e| WireError::Malformed(e.to_string()))?;
    super::validate::check(&m, bytes.len()).map_err(WireError::Invalid)?;
    Ok((m, bytes.len() - used - body))
}

/// Counts of what a receiver got and dropped.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct WireStats {
    pub received: u64,
    pub bad_header: u64,
    pub unknown_version: u64,
    pub malformed: u64,
    pub trailing_bytes: u64,
    /// Decoded but from an older term, an unknown subgraph or a round already handled.
    pub stale: u64,
    /// Decoded but breaking a rule of [`super::validate`], by cause (`message.field: rule`).
    pub invalid: BTreeMap<String, u64>,
    /// Well-formed but refused by the receiver's state (a plan not from the elected
    /// aggregator, a round outside the receiver's clock window, a node another host speaks
    /// for, …), by cause.
    pub refused: BTreeMap<&'static str, u64>,
}

/// Adds one to a counter; the new count.
fn bump(c: &mut u64) -> u64 {
    *c += 1;
    *c
}

/// A received message decoded where it arrived (a transport's receive thread), so that the
/// state machine's thread, busy solving, only counts and handles it.
#[derive(Clone, Debug)]
pub struct Decoded {
    pub result: Result<(Message, usize), WireError>,
    /// Bytes received.
    pub len: usize,
}

impl Decoded {
    pub fn of(bytes: &[u8]) -> Self {
        Self { result: decode(bytes), len: bytes.len() }
    }

    /// A message of `len` bytes the receiver's gate kept from being decoded.
    pub fn not_admitted(len: usize) -> Self {
        Self { result: Err(WireError::NotAdmitted), len }
    }
}

impl WireStats {
    /// Decodes `bytes`, counting the outcome; `None` when the message is dropped.
    pub fn accept(&mut self, key: &str, bytes: &[u8]) -> Option<Message> {
        self.count(key, Decoded::of(bytes))
    }

    /// Counts a message decoded elsewhere (see [`Decoded`]); `None` when it is dropped.
    pub fn count(&mut self, key: &str, d: Decoded) -> Option<Message> {
        let bytes_len = d.len;
        match d.result {
            Ok((m, extra)) => {
                self.received += 1;
                if extra > 0 {
                    self.trailing_bytes += 1;
                    tracing::debug!(key, extra, "message has trailing bytes (newer writer?)");
                }
                Some(m)
            }
            Err(e) => {
                let n = match &e {
                    WireError::BadHeader => bump(&mut self.bad_header),
                    WireError::UnknownVersion(_) => bump(&mut self.unknown_version),
                    WireError::Malformed(_) => bump(&mut self.malformed),
                    WireError::Invalid(i) => bump(self.invalid.entry(i.cause()).or_insert(0)),
                    WireError::NotAdmitted => {
                        bump(self.refused.entry("measurements from no known node or host").or_insert(0))
                    }
                };
                // the 1st, 2nd, 4th, 8th, … of each cause: a flood is said, not written out
                if n.is_power_of_two() {
                    tracing::warn!(key, error = %e, len = bytes_len, of_this_cause = n, "dropped a message");
                }
                None
            }
        }
    }

    /// A well-formed message refused by the receiver's state, counted under `cause` (logged
    /// as [`WireStats::count`] logs drops).
    pub fn refuse(&mut self, cause: &'static str) {
        let n = bump(self.refused.entry(cause).or_insert(0));
        if n.is_power_of_two() {
            tracing::warn!(cause, of_this_cause = n, "refused a message");
        }
    }

    /// Messages dropped for what they were (not for being stale or refused by state).
    pub fn dropped(&self) -> u64 {
        self.bad_header + self.unknown_version + self.malformed + self.invalid.values().sum::<u64>()
    }

    /// Messages refused by the receiver's state.
    pub fn refused_total(&self) -> u64 {
        self.refused.values().sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch() -> Message {
        Message::Measurements(MeasBatch {
            node: "n01".into(),
            round: 7,
            t: 0.35,
            sent_unix_us: 1,
            attitude: Some((0.01, -0.02)),
            anchor: None,
            ranges: vec![WireRange {
                to: "n02".into(),
                report: crate::model::network::RangeReport {
                    range_m: 3.5,
                    range_std_m: Some(0.1),
                    azimuth_rad: Some(0.2),
                    elevation_rad: None,
                    angle_std_rad: None,
                    los: Some(true),
                },
            }],
        })
    }

    /// A range on the wire is the peer and then the report's fields, flat: the bytes of
    /// version 1 from before the report was its own type.
    #[test]
    fn a_range_encodes_as_its_flat_fields() {
        let Message::Measurements(b) = batch() else { unreachable!() };
        let (r, p) = (&b.ranges[0], &b.ranges[0].report);
        let flat = (&r.to, p.range_m, p.range_std_m, p.azimuth_rad, p.elevation_rad, p.angle_std_rad, p.los);
        let nested = bincode::serde::encode_to_vec(r, config()).unwrap();
        assert_eq!(nested, bincode::serde::encode_to_vec(flat, config()).unwrap());
    }

    #[test]
    fn a_batch_s_length_is_its_encoding_s() {
        let Message::Measurements(b) = batch() else { unreachable!() };
        assert_eq!(batch_len(&b), bincode::serde::encode_to_vec(&b, config()).unwrap().len());
    }

    #[test]
    fn round_trip_and_rejections() {
        let m = batch();
        let bytes = encode(&m);
        assert_eq!(decode(&bytes), Ok((m.clone(), 0)));
        let mut stats = WireStats::default();
        assert!(stats.accept("k", b"garbage!").is_none());
        assert!(stats.accept("k", &[]).is_none());
        // a future version is rejected, not misread
        let mut v2 = bincode::serde::encode_to_vec(Header { magic: MAGIC, version: 2 }, config()).unwrap();
        v2.extend(&bytes[6..]);
        assert!(matches!(decode(&v2), Err(WireError::UnknownVersion(2))));
        assert!(stats.accept("k", &v2).is_none());
        // truncated body
        assert!(matches!(decode(&bytes[..bytes.len() - 3]), Err(WireError::Malformed(_))));
        // appended bytes: decoded, counted
        let mut longer = bytes.clone();
        longer.extend([0u8; 4]);
        assert_eq!(stats.accept("k", &longer), Some(m));
        assert_eq!((stats.received, stats.bad_header, stats.unknown_version, stats.trailing_bytes), (1, 2, 1, 1));
    }
}
