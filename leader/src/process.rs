//! A [`LeaderCore`] over a [`Transport`]: subscriptions and the liveliness token on start, then
//! steps that hand what arrived to the core, tick it, and publish what it returns.

use crate::basin::BasinResult;
use crate::{LeaderCore, Output};
use std::sync::mpsc;
use std::time::Duration;
use swarmloc::protocol::keys::Role;
use swarmloc::protocol::Liveliness;
use swarmloc::transport::{Event, Transport, TransportError};

/// Where basin checks ([`crate::basin::BasinJob`]) run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Jobs {
    /// At once, after the tick that asked for them (a scripted clock does not move meanwhile).
    Inline,
    /// On a worker thread each; the result is handed to the core at a later step.
    Threads,
}

/// A running leader.
pub struct LeaderProcess<T: Transport> {
    core: LeaderCore,
    transport: T,
    /// The measurement keys subscribed to now (see [`LeaderCore::hearing`]).
    hearing: Vec<String>,
    jobs: Jobs,
    done_tx: mpsc::Sender<BasinResult>,
    done_rx: mpsc::Receiver<BasinResult>,
}

impl<T: Transport> LeaderProcess<T> {
    /// Subscribes what the core listens to and the swarm's liveliness, then declares this
    /// leader's token (last: others see it once it can receive).
    pub fn start(core: LeaderCore, mut transport: T, jobs: Jobs) -> Result<Self, TransportError> {
        for pattern in core.subscriptions() {
            transport.subscribe(&pattern)?;
        }
        transport.watch_tokens(&core.keys().alive_all())?;
        let (done_tx, done_rx) = mpsc::channel();
        let mut p = Self { core, transport, jobs, hearing: Vec::new(), done_tx, done_rx };
        p.follow_plan()?;
        p.transport.declare_token(&p.core.keys().alive(Role::Leader, &p.core.id))?;
        Ok(p)
    }

    /// Subscribes to the measurement keys the core is to hear now and drops the others (see
    /// [`LeaderCore::hearing`]); measurements are decoded only from known nodes and hosts (see
    /// [`LeaderCore::gate`]). A subscription that fails is logged and tried again at the next
    /// change.
    fn follow_plan(&mut self) -> Result<(), TransportError> {
        let Some(wanted) = self.core.hearing() else { return Ok(()) };
        for p in self.hearing.iter().filter(|p| !wanted.contains(p)) {
            self.transport.unsubscribe(p);
        }
        let mut result = Ok(());
        for p in wanted.iter().filter(|p| !self.hearing.contains(p)) {
            if let Err(e) = self.transport.subscribe_gated(p, self.core.gate()) {
                tracing::warn!(pattern = %p, error = %e, "subscribing to a subgraph's measurements failed");
                result = Err(e);
            }
        }
        tracing::debug!(id = %self.core.id, hearing = ?wanted, "measurement subscriptions");
        self.hearing = wanted;
        result
    }

    pub fn core(&self) -> &LeaderCore {
        &self.core
    }

    pub fn core_mut(&mut self) -> &mut LeaderCore {
        &mut self.core
    }

    pub fn transport(&self) -> &T {
        &self.transport
    }

    /// Messages the transport dropped because this process did not take them in time.
    pub fn queue_drops(&self) -> u64 {
        self.transport.queue_drops()
    }

    /// Hands the core what has arrived (waiting at most `wait` for it) and the basin checks
    /// that finished, each stamped by `clock` (µs since the Unix epoch); returns how many
    /// events there were. Outputs other than publications go to `sink`.
    pub fn receive(&mut self, clock: &dyn Fn() -> u64, wait: Duration, sink: &mut dyn FnMut(Output)) -> usize {
        for r in self.done_rx.try_iter() {
            self.core.on_basin_result(r);
        }
        let events = self.transport.recv(wait);
        let count = events.len();
        let mut outs = Vec::new();
        for e in events {
            match e {
                Event::Message { key, message } => outs.extend(self.core.on_decoded(&key, message, clock())),
                Event::Token { key, alive } => {
                    if let Some((role, id)) = self.core.keys().parse_alive(&key) {
                        self.core.on_liveliness(&Liveliness { role, id: id.to_string(), alive });
                    }
                }
            }
        }
        let mut jobs = Vec::new();
        for o in outs {
            route(&mut self.transport, &mut jobs, sink, o);
        }
        self.run_jobs(jobs);
        let _ = self.follow_plan();
        count
    }

    /// Ticks the core at `now_us`, acting on each output as the core hands it over: the pose
    /// table is published before the core goes on to the next round's edge selection.
    pub fn tick(&mut self, now_us: u64, sink: &mut dyn FnMut(Output)) {
        let mut jobs = Vec::new();
        let transport = &mut self.transport;
        self.core.tick_into(now_us, &mut |o| route(transport, &mut jobs, sink, o));
        self.run_jobs(jobs);
        let _ = self.follow_plan();
    }

    /// [`Self::receive`], then [`Self::tick`].
    pub fn step(&mut self, clock: &dyn Fn() -> u64, wait: Duration, sink: &mut dyn FnMut(Output)) {
        self.receive(clock, wait, sink);
        self.tick(clock(), sink);
    }

    fn run_jobs(&mut self, jobs: Vec<crate::basin::BasinJob>) {
        for job in jobs {
            match self.jobs {
                Jobs::Inline => {
                    let r = job.run();
                    self.core.on_basin_result(r);
                }
                Jobs::Threads => {
                    let tx = self.done_tx.clone();
                    std::thread::spawn(move || {
                        let _ = tx.send(job.run());
                    });
                }
            }
        }
    }
}

fn route<T: Transport>(
    transport: &mut T,
    jobs: &mut Vec<crate::basin::BasinJob>,
    sink: &mut dyn FnMut(Output),
    o: Output,
) {
    match o {
        Output::Publish { key, bytes } => transport.publish(&key, bytes),
        Output::Job(job) => jobs.push(*job),
        other => sink(other),
    }
}
