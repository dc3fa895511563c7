//! A whole swarm in one test process: leader and agent processes, each on its own endpoint of
//! an in-memory bus (the same `Transport` the zenoh processes run over), driven by a scripted
//! clock. Basin checks run inline, so a run is repeatable.

use std::time::Duration;
use swarmloc::protocol::keys::Keys;
use swarmloc::protocol::wire::{self, MeasBatch, Message, PoseTable};
use swarmloc::transport::memory::{MemoryBus, MemoryTransport};
use swarmloc_agent::process::AgentProcess;
use swarmloc_agent::AgentCore;
use swarmloc_leader::process::{Jobs, LeaderProcess};
use swarmloc_leader::{LeaderCore, Output};

pub struct Swarm {
    pub bus: MemoryBus,
    pub now_us: u64,
    /// `None` once killed.
    pub leaders: Vec<Option<LeaderProcess<MemoryTransport>>>,
    /// Leaders stopped (see [`Swarm::pause_leader`]).
    pub paused: Vec<bool>,
    pub agents: Vec<Option<AgentProcess<MemoryTransport>>>,
    /// Agents not started yet (see [`Swarm::start_agent`]).
    pub waiting: Vec<Option<AgentCore>>,
    /// Pose tables the aggregators produced, in order, with the time they became readable.
    pub tables: Vec<(u64, PoseTable)>,
    /// Every measurement batch published, in order (what the leaders fused).
    pub measured: Vec<MeasBatch>,
}

impl Swarm {
    /// Starts agent `i` if it is waiting.
    pub fn start_agent(&mut self, i: usize) {
        if let Some(core) = self.waiting[i].take() {
            self.agents[i] = Some(AgentProcess::start(core, self.bus.endpoint()).expect("agent starts"));
        }
    }

    /// Every leader and agent, with the agents `held` not started (they join later, at
    /// [`Swarm::start_agent`]).
    pub fn new_holding(leaders: Vec<LeaderCore>, agents: Vec<AgentCore>, start_us: u64, held: &[usize]) -> Self {
        let bus = MemoryBus::new();
        bus.record();
        let leaders: Vec<_> = leaders
            .into_iter()
            .map(|core| Some(LeaderProcess::start(core, bus.endpoint(), Jobs::Inline).expect("leader starts")))
            .collect();
        let paused = vec![false; leaders.len()];
        let waiting: Vec<Option<AgentCore>> = agents.into_iter().map(Some).collect();
        let mut swarm = Self {
            bus,
            now_us: start_us,
            leaders,
            paused,
            agents: waiting.iter().map(|_| None).collect(),
            waiting,
            tables: Vec::new(),
            measured: Vec::new(),
        };
        for i in (0..swarm.waiting.len()).filter(|i| !held.contains(i)) {
            swarm.start_agent(i);
        }
        swarm
    }

    pub fn leader(&self, i: usize) -> &LeaderCore {
        self.leaders[i].as_ref().expect("a live leader").core()
    }

    pub fn agent(&self, i: usize) -> &AgentCore {
        self.agents[i].as_ref().expect("a live agent").core()
    }

    /// Stops (SIGSTOP) or resumes leader `i`: while stopped it neither receives nor ticks, and
    /// its token stays.
    pub fn pause_leader(&mut self, i: usize, paused: bool) {
        if let Some(l) = self.leaders[i].as_ref() {
            l.transport().set_paused(paused);
        }
        self.paused[i] = paused;
    }

    /// Starts `core` as leader `i` again (a restarted process, on a new endpoint).
    pub fn restart_leader(&mut self, i: usize, core: LeaderCore) {
        self.leaders[i] = Some(LeaderProcess::start(core, self.bus.endpoint(), Jobs::Inline).expect("leader starts"));
        self.paused[i] = false;
        self.settle();
    }

    /// Kills leader `i`: its endpoint, and with it its token, disappears.
    pub fn kill_leader(&mut self, i: usize) {
        self.leaders[i] = None;
        self.settle();
    }

    /// Kills agent process `i`: its nodes' tokens disappear.
    pub fn kill_agent(&mut self, i: usize) {
        self.agents[i] = None;
        self.settle();
    }

    /// Puts raw bytes on `key`, as any peer on the network could, and lets the swarm react.
    pub fn inject(&mut self, key: &str, bytes: &[u8]) {
        self.bus.inject(key, bytes);
        self.settle();
    }

    /// Delivers until nothing is left in any inbox.
    fn settle(&mut self) {
        let now = self.now_us;
        while self.bus.pending() {
            for (l, _) in self.leaders.iter_mut().zip(&self.paused).filter(|(_, p)| !**p) {
                let Some(l) = l.as_mut() else { continue };
                let tables = &mut self.tables;
                l.receive(&|| now, Duration::ZERO, &mut |o| {
                    if let Output::Table(t) = o {
                        tables.push((now, t));
                    }
                });
            }
            for a in self.agents.iter_mut().flatten() {
                a.receive(Duration::ZERO, &mut |_| {});
            }
        }
        for (key, bytes) in self.bus.published() {
            if Keys::topic(&key) == Some("meas") {
                match wire::decode(&bytes) {
                    Ok((Message::Measurements(b), _)) => self.measured.push(b),
                    Ok((Message::MeasBundle(m), _)) => self.measured.extend(m.batches),
                    _ => {}
                }
            }
        }
    }

    /// Advances the clock by `dt_us`: every agent ticks, then every leader in turn, each
    /// followed by the deliveries it causes.
    pub fn step(&mut self, dt_us: u64) {
        self.now_us += dt_us;
        let now = self.now_us;
        for a in self.agents.iter_mut().flatten() {
            a.tick(now, &mut |_| {});
        }
        self.settle();
        for k in 0..self.leaders.len() {
            if self.paused[k] {
                continue;
            }
            if let Some(l) = self.leaders[k].as_mut() {
                let tables = &mut self.tables;
                l.tick(now, &mut |o| {
                    if let Output::Table(t) = o {
                        tables.push((now, t));
                    }
                });
            }
            self.settle();
        }
    }
}
