//! The in-memory [`Transport`]: every process of a swarm in one thread, each with an endpoint of
//! one [`MemoryBus`], for tests with a scripted clock.
//!
//! A publication is queued at once in the inbox of every endpoint whose subscriptions match it
//! (the publisher's own included, as zenoh does), in publication order; nothing is delivered
//! until the endpoint asks ([`Transport::recv`], which never waits). A token reaches every
//! watcher at once; dropping an endpoint takes its tokens away, as a process that died would.

use super::{key_matches, Event, Transport, TransportError};
use crate::protocol::wire::Decoded;
use std::cell::RefCell;
use std::collections::{BTreeMap, VecDeque};
use std::rc::Rc;
use std::time::Duration;

#[derive(Default)]
struct Endpoint {
    open: bool,
    /// A stopped process (SIGSTOP): its inbox fills, its tokens stay, it takes nothing.
    paused: bool,
    subscriptions: Vec<String>,
    watches: Vec<String>,
    inbox: VecDeque<Event>,
}

#[derive(Default)]
struct Bus {
    endpoints: Vec<Endpoint>,
    /// Each declared token and the endpoint that holds it.
    tokens: BTreeMap<String, usize>,
    /// Every publication, in order, while recording is on.
    log: Option<Vec<(String, Vec<u8>)>>,
}

impl Bus {
    fn deliver(&mut self, key: &str, payload: &[u8]) {
        if let Some(log) = self.log.as_mut() {
            log.push((key.to_string(), payload.to_vec()));
        }
        for e in self.endpoints.iter_mut().filter(|e| e.open) {
            if e.subscriptions.iter().any(|p| key_matches(p, key)) {
                e.inbox.push_back(Event::Message { key: key.to_string(), message: Decoded::of(payload) });
            }
        }
    }

    fn token(&mut self, key: &str, alive: bool) {
        for e in self.endpoints.iter_mut().filter(|e| e.open) {
            if e.watches.iter().any(|p| key_matches(p, key)) {
                e.inbox.push_back(Event::Token { key: key.to_string(), alive });
            }
        }
    }
}

/// A bus that in-memory endpoints share.
#[derive(Clone, Default)]
pub struct MemoryBus {
    bus: Rc<RefCell<Bus>>,
}

impl MemoryBus {
    pub fn new() -> Self {
        Self::default()
    }

    /// A new endpoint: one process's transport.
    pub fn endpoint(&self) -> MemoryTransport {
        let mut b = self.bus.borrow_mut();
        b.endpoints.push(Endpoint { open: true, ..Endpoint::default() });
        MemoryTransport { bus: self.bus.clone(), id: b.endpoints.len() - 1 }
    }

    /// Puts raw bytes on `key`, as any peer on the network could.
    pub fn inject(&self, key: &str, payload: &[u8]) {
        self.bus.borrow_mut().deliver(key, payload);
    }

    /// Whether some open endpoint has events it has not received.
    pub fn pending(&self) -> bool {
        self.bus.borrow().endpoints.iter().any(|e| e.open && !e.paused && !e.inbox.is_empty())
    }

    /// From now on, keep every publication (see [`MemoryBus::published`]).
    pub fn record(&self) {
        self.bus.borrow_mut().log.get_or_insert_with(Vec::new);
    }

    /// The publications kept since [`MemoryBus::record`], oldest first, and forgets them.
    pub fn published(&self) -> Vec<(String, Vec<u8>)> {
        self.bus.borrow_mut().log.as_mut().map(std::mem::take).unwrap_or_default()
    }
}

/// One endpoint of a [`MemoryBus`].
pub struct MemoryTransport {
    bus: Rc<RefCell<Bus>>,
    id: usize,
}

impl MemoryTransport {
    fn with<R>(&self, f: impl FnOnce(&mut Endpoint) -> R) -> R {
        f(&mut self.bus.borrow_mut().endpoints[self.id])
    }

    /// Stops (or resumes) this endpoint's process as SIGSTOP would: what arrives queues, its
    /// tokens stay, and [`MemoryBus::pending`] does not wait for it.
    pub fn set_paused(&self, paused: bool) {
        self.with(|e| e.paused = paused);
    }
}

impl Transport for MemoryTransport {
    fn subscribe(&mut self, pattern: &str) -> Result<(), TransportError> {
        self.with(|e| e.subscriptions.push(pattern.to_string()));
        Ok(())
    }

    fn unsubscribe(&mut self, pattern: &str) {
        self.with(|e| e.subscriptions.retain(|p| p != pattern));
    }

    fn watch_tokens(&mut self, pattern: &str) -> Result<(), TransportError> {
        let mut b = self.bus.borrow_mut();
        let present: Vec<String> = b.tokens.keys().filter(|k| key_matches(pattern, k)).cloned().collect();
        let e = &mut b.endpoints[self.id];
        e.watches.push(pattern.to_string());
        e.inbox.extend(present.into_iter().map(|key| Event::Token { key, alive: true }));
        Ok(())
    }

    fn declare_token(&mut self, key: &str) -> Result<(), TransportError> {
        let mut b = self.bus.borrow_mut();
        if b.tokens.insert(key.to_string(), self.id).is_none() {
            b.token(key, true);
        }
        Ok(())
    }

    fn undeclare_token(&mut self, key: &str) {
        let mut b = self.bus.borrow_mut();
        if b.tokens.get(key) == Some(&self.id) {
            b.tokens.remove(key);
            b.token(key, false);
        }
    }

    fn publish(&mut self, key: &str, payload: Vec<u8>) {
        self.bus.borrow_mut().deliver(key, &payload);
    }

    fn recv(&mut self, _timeout: Duration) -> Vec<Event> {
        self.with(|e| e.inbox.drain(..).collect())
    }
}

impl Drop for MemoryTransport {
    /// The process is gone: its tokens with it, and nothing more is delivered to it.
    fn drop(&mut self) {
        let mut b = self.bus.borrow_mut();
        b.endpoints[self.id].open = false;
        b.endpoints[self.id].inbox.clear();
        let held: Vec<String> = b.tokens.iter().filter(|(_, &o)| o == self.id).map(|(k, _)| k.clone()).collect();
        for k in held {
            b.tokens.remove(&k);
            b.token(&k, false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::wire::{encode, Message, Schedule, Term};

    fn schedule() -> Vec<u8> {
        encode(&Message::Schedule(Schedule {
            term: Term { epoch: 1, leader: "l".into() },
            round: 3,
            node: "n1".into(),
            peers: None,
            full_every_rounds: 0,
        }))
    }

    #[test]
    fn publications_reach_matching_subscriptions_in_order() {
        let bus = MemoryBus::new();
        let (mut a, mut b) = (bus.endpoint(), bus.endpoint());
        a.subscribe("s/schedule/*").unwrap();
        b.publish("s/schedule/n1", schedule());
        b.publish("s/other", schedule());
        b.publish("s/schedule/n2", schedule());
        let keys: Vec<String> = a
            .recv(Duration::ZERO)
            .into_iter()
            .map(|e| match e {
                Event::Message { key, message } => {
                    assert!(message.result.is_ok());
                    key
                }
                Event::Token { .. } => panic!("no token was declared"),
            })
            .collect();
        assert_eq!(keys, ["s/schedule/n1", "s/schedule/n2"]);
        assert!(b.recv(Duration::ZERO).is_empty(), "b subscribed to nothing");
        a.unsubscribe("s/schedule/*");
        b.publish("s/schedule/n1", schedule());
        assert!(!bus.pending());
    }

    #[test]
    fn tokens_are_seen_late_and_leave_with_their_endpoint() {
        let bus = MemoryBus::new();
        let mut a = bus.endpoint();
        a.declare_token("s/alive/leader/a").unwrap();
        let mut w = bus.endpoint();
        w.watch_tokens("s/alive/**").unwrap();
        let mut b = bus.endpoint();
        b.declare_token("s/alive/agent/n1").unwrap();
        drop(a);
        b.undeclare_token("s/alive/agent/n1");
        let seen: Vec<(String, bool)> = w
            .recv(Duration::ZERO)
            .into_iter()
            .filter_map(|e| match e {
                Event::Token { key, alive } => Some((key, alive)),
                Event::Message { .. } => None,
            })
            .collect();
        let expect = [
            ("s/alive/leader/a", true),
            ("s/alive/agent/n1", true),
            ("s/alive/leader/a", false),
            ("s/alive/agent/n1", false),
        ];
        assert_eq!(seen, expect.map(|(k, a)| (k.to_string(), a)));
    }
}
