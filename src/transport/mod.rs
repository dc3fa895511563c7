//! How the runtime's processes reach each other: the [`Transport`] trait (publish, subscribe,
//! liveliness), an in-memory implementation for tests ([`memory`]: a whole swarm in one process,
//! driven by a scripted clock), and the real ones behind the `transport` feature: zenoh
//! ([`zenoh`]) between processes and machines, iceoryx2 shared memory ([`shm`]) for pose readers
//! on the same machine. The leader and agent processes run over any [`Transport`]; zenoh and
//! iceoryx2 types do not appear outside these modules.

#[cfg(feature = "transport")]
pub mod auth;
pub mod memory;
#[cfg(feature = "transport")]
pub mod process;
#[cfg(feature = "transport")]
pub mod shm;
#[cfg(feature = "transport")]
pub mod zenoh;

use crate::protocol::wire::Decoded;
use std::time::Duration;

/// What arrives at a process.
#[derive(Debug)]
pub enum Event {
    /// A message on `key`, decoded where it arrived (see [`Decoded`]).
    Message { key: String, message: Decoded },
    /// A liveliness token under a watched pattern appeared (`alive`) or went away.
    Token { key: String, alive: bool },
}

/// A receiver's choice, on its receive thread, of what is worth decoding: `false` for a key
/// drops its message undecoded (delivered as [`crate::protocol::wire::WireError::NotAdmitted`]).
pub type Gate = std::sync::Arc<dyn Fn(&str) -> bool + Send + Sync>;

/// A transport that could not do what was asked.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    #[error("subscribing {pattern}: {detail}")]
    Subscribe { pattern: String, detail: String },
    #[error("liveliness {key}: {detail}")]
    Liveliness { key: String, detail: String },
    #[error("opening the transport: {0}")]
    Open(String),
}

/// Publish–subscribe with liveliness tokens, as zenoh offers it.
///
/// Every message published on a key reaches every subscription that matches it (key
/// expressions: `*` one chunk, `**` any number), the publisher's own included, in publication
/// order per publisher. A token is seen by every watcher of a matching pattern, those that
/// start watching later included, and its disappearance is seen when it is undeclared or its
/// process is gone.
pub trait Transport {
    /// Delivers what matches `pattern` from now on (see [`Transport::recv`]).
    fn subscribe(&mut self, pattern: &str) -> Result<(), TransportError>;
    /// [`Transport::subscribe`], decoding only what `admit` lets through (transports that decode
    /// on the caller's thread may ignore it: the receiver's own checks still apply).
    fn subscribe_gated(&mut self, pattern: &str, admit: Gate) -> Result<(), TransportError> {
        let _ = admit;
        self.subscribe(pattern)
    }
    /// Stops delivering what only `pattern` matched.
    fn unsubscribe(&mut self, pattern: &str);
    /// Reports the tokens under `pattern`: those present now, then each change.
    fn watch_tokens(&mut self, pattern: &str) -> Result<(), TransportError>;
    /// Declares a liveliness token on `key`, held until undeclared or the transport is dropped.
    fn declare_token(&mut self, key: &str) -> Result<(), TransportError>;
    fn undeclare_token(&mut self, key: &str);
    /// Publishes `payload` on `key`. A failure is logged, not returned: a lost publication is
    /// what every receiver must survive anyway.
    fn publish(&mut self, key: &str, payload: Vec<u8>);
    /// What has arrived, waiting at most `timeout` for the first event (an in-memory transport
    /// never waits: its clock is scripted).
    fn recv(&mut self, timeout: Duration) -> Vec<Event>;
    /// Messages dropped because the process did not take them in time (its receive queue was
    /// full): a process that stalls loses the oldest news, never blocks its publishers.
    fn queue_drops(&self) -> u64 {
        0
    }
}

/// Does `key` match the key expression `pattern` (`*` one chunk, `**` any number)?
pub fn key_matches(pattern: &str, key: &str) -> bool {
    fn go(p: &[&str], k: &[&str]) -> bool {
        match (p.first(), k.first()) {
            (None, None) => true,
            (Some(&"**"), _) => go(&p[1..], k) || (!k.is_empty() && go(p, &k[1..])),
            (Some(&"*"), Some(_)) => go(&p[1..], &k[1..]),
            (Some(a), Some(b)) if a == b => go(&p[1..], &k[1..]),
            _ => false,
        }
    }
    let p: Vec<&str> = pattern.split('/').collect();
    let k: Vec<&str> = key.split('/').collect();
    go(&p, &k)
}

/// Microseconds since the Unix epoch: the runtime's clock (rounds, latencies).
pub fn now_us() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::key_matches;

    #[test]
    fn patterns_match_like_zenoh() {
        assert!(key_matches("a/meas/*", "a/meas/n1"));
        assert!(!key_matches("a/meas/*", "a/meas/n1/x"));
        assert!(key_matches("a/**", "a/b/c"));
        assert!(key_matches("a/**", "a"));
        assert!(!key_matches("a/b", "a/c"));
    }
}
