//! An [`AgentCore`] over a [`Transport`]: its nodes' subscriptions and liveliness tokens on
//! start, then steps that hand what arrived to the core, tick it, and publish each round.

use crate::{AgentCore, Output};
use std::time::Duration;
use swarmloc::model::format::Record;
use swarmloc::protocol::keys::Role;
use swarmloc::transport::{Event, Transport, TransportError};

/// A running agent.
pub struct AgentProcess<T: Transport> {
    core: AgentCore,
    transport: T,
}

impl<T: Transport> AgentProcess<T> {
    /// Subscribes its nodes' schedules and poses, then declares a token per node and, when it
    /// bundles, one per node under its host (the nodes its bundles may carry).
    pub fn start(core: AgentCore, mut transport: T) -> Result<Self, TransportError> {
        for pattern in core.subscriptions() {
            transport.subscribe(&pattern)?;
        }
        for n in &core.nodes {
            if core.bundles() {
                transport.declare_token(&core.keys().hosted(&core.host_id(), n))?;
            }
            transport.declare_token(&core.keys().alive(Role::Agent, n))?;
        }
        Ok(Self { core, transport })
    }

    pub fn core(&self) -> &AgentCore {
        &self.core
    }

    /// A record from the device driver (the stdin source).
    pub fn push_record(&mut self, r: Record) {
        self.core.push_record(r);
    }

    /// Hands the core what has arrived (waiting at most `wait`); its own poses go to `sink`.
    pub fn receive(&mut self, wait: Duration, sink: &mut dyn FnMut(Output)) -> usize {
        let events = self.transport.recv(wait);
        let count = events.len();
        for e in events {
            if let Event::Message { key, message } = e {
                for o in self.core.on_decoded(&key, message) {
                    self.route(o, sink);
                }
            }
        }
        count
    }

    /// Publishes a new round's batches when `now_us` enters one.
    pub fn tick(&mut self, now_us: u64, sink: &mut dyn FnMut(Output)) {
        for o in self.core.tick(now_us) {
            self.route(o, sink);
        }
    }

    fn route(&mut self, o: Output, sink: &mut dyn FnMut(Output)) {
        match o {
            Output::Publish { key, bytes } => self.transport.publish(&key, bytes),
            other => sink(other),
        }
    }

    /// Microseconds from `now_us` to the start of the next round.
    pub fn until_next_round(&self, now_us: u64) -> u64 {
        self.core.until_next_round(now_us)
    }
}
