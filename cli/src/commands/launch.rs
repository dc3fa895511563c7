//! `swarmloc launch`: a whole swarm as local processes — leader candidates and agents over
//! zenoh on loopback, the pose table read from shared memory — with its accuracy, latency and
//! failover measured as it runs and against the same measurements solved offline.

use crate::args::parse_duration;
use crate::hosts::EmulatedHosts;
use anyhow::{bail, Context, Result};
use clap::Args;
use std::collections::{BTreeMap, HashMap, VecDeque};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarmloc::analysis::eval::{evaluate, percentile};
use swarmloc::io::{config_or_default, scenario_config};
use swarmloc::model::format::{Record, TruthRecord};
use swarmloc::model::network::Network;
use swarmloc::protocol::keys::Keys;
use swarmloc::protocol::wire::{Decoded, MeasBatch, Message, WireStats};
use swarmloc::sim::{ScenarioArgs, World};
use swarmloc::solve::{pose_records, solve, Quiet};
use swarmloc::transport::auth::{AuthRole, Authority, Identity};
use swarmloc::transport::process::stop_signal;
use swarmloc::transport::shm::{LocalTable, PoseTableReader};
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};
use swarmloc::transport::{now_us, Event, Transport};
use swarmloc_leader::LeaderConfig;

#[derive(Args, Debug)]
pub struct LaunchArgs {
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Leader processes (candidates; the lowest id aggregates)
    #[arg(long, default_value_t = 3)]
    pub leaders: usize,
    /// Run time (e.g. 30s, 500ms, 2m)
    #[arg(long, default_value = "30s", value_parser = parse_duration)]
    pub duration: Duration,
    /// Simulated nodes per agent process (default: 1 up to 64 nodes, else 16 processes)
    #[arg(long)]
    pub nodes_per_agent: Option<usize>,
    /// Round period (ms): 50 = 20 Hz
    #[arg(long, default_value_t = 50)]
    pub period_ms: u64,
    /// Leader TOML for every leader
    #[arg(long)]
    pub leader_config: Option<PathBuf>,
    /// Kill the aggregator (SIGKILL) at this time and measure the failover
    #[arg(long, value_parser = parse_duration)]
    pub kill_leader_at: Option<Duration>,
    /// Stop the aggregator (SIGSTOP) at this time for --stop-for, and measure until another
    /// leader's tables come
    #[arg(long, value_parser = parse_duration)]
    pub stop_leader_at: Option<Duration>,
    #[arg(long, default_value = "10s", value_parser = parse_duration)]
    pub stop_for: Duration,
    /// Kill one agent process at this time and measure until its node is reported lost
    #[arg(long, value_parser = parse_duration)]
    pub kill_agent_at: Option<Duration>,
    /// Leaders write every measurement and pose they handle under `DIR/<leader-id>/`
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Print the final summary as one JSON object (the last line)
    #[arg(long)]
    pub json: bool,
    /// Keep every process's log (in the temporary directory `launch` prints) after a run that
    /// went well; with `RUST_LOG=swarmloc=debug` they hold each solve's timings
    #[arg(long)]
    pub keep_logs: bool,
    /// Draw the last map the aggregator shared against the truth (SVG, as `eval --plot`)
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// Attack the swarm while it runs: this many hostile messages per second from the launch's
    /// own session (garbage, truncations, replays, valid encodings with extreme rounds, epochs,
    /// counts and NaNs under the real nodes' and leaders' names), from --hostile-from on
    #[arg(long, default_value_t = 0.0)]
    pub hostile: f64,
    #[arg(long, default_value = "5s", value_parser = parse_duration)]
    pub hostile_from: Duration,
    /// Who the rogue of --hostile is: `agent` holds agent-000's certificate (a compromised
    /// device that knows the swarm's names), `stranger` has none
    #[arg(long, default_value = "agent", value_parser = ["agent", "stranger"])]
    pub hostile_as: String,
    /// The run fails when no table comes for this long after the first one
    #[arg(long, default_value = "5s", value_parser = parse_duration)]
    pub max_table_gap: Duration,
    /// Kill the router (SIGKILL) at this time, start it again after --router-down-for, and
    /// measure until tables come again and until they come from one aggregator's term
    #[arg(long, value_parser = parse_duration)]
    pub restart_router_at: Option<Duration>,
    #[arg(long, default_value = "3s", value_parser = parse_duration)]
    pub router_down_for: Duration,
    /// Start a `watch` reader, stop it (SIGSTOP) at this time for --stop-for, and measure the
    /// longest wait for a table meanwhile
    #[arg(long, value_parser = parse_duration)]
    pub stop_watch_at: Option<Duration>,
    /// Without TLS and access control: launch's own session is a zenoh peer that every process
    /// connects to on loopback, and any process on this machine can join the swarm
    #[arg(long)]
    pub insecure: bool,
    /// Split the swarm over this many hosts emulated on this machine (Linux, root): each its own
    /// network namespace with its own router (linked to the first host's, as sites of one
    /// deployment), leaders and agent processes placed on the hosts in turn, each host under
    /// its own CPU quota
    #[arg(long, default_value_t = 1)]
    pub hosts: usize,
    /// Each emulated host's CPU quota (cores) [default: the machine's cores over --hosts]
    #[arg(long)]
    pub host_cpus: Option<f64>,
}

/// Where a launch's processes meet: by default a `swarmloc router` child with mutual TLS and
/// access control, every process a client with its own certificate (issued into the log
/// directory by a throwaway authority); with --insecure, launch's own session as a peer.
struct Hub {
    endpoint: String,
    /// With emulated hosts, each host's router (the first is `endpoint`).
    sites: Vec<String>,
    /// The authority's directory (`None`: insecure).
    certs: Option<PathBuf>,
}

impl Hub {
    /// The zenoh flags of the process whose identity is `stem` (`<role>-<id>`).
    fn args(&self, stem: &str) -> Vec<String> {
        self.args_on(stem, 0)
    }

    /// [`Self::args`] of a process on emulated host `host`: it connects to its host's router.
    fn args_on(&self, stem: &str, host: usize) -> Vec<String> {
        let endpoint = self.sites.get(host).unwrap_or(&self.endpoint).clone();
        match &self.certs {
            Some(dir) => vec![
                "--zenoh-config".into(),
                dir.join(format!("{stem}.json5")).display().to_string(),
                "--connect".into(),
                endpoint,
            ],
            None => vec!["--connect".into(), endpoint, "--insecure".into()],
        }
    }

    /// The zenoh session options of launch's own observer (a reader).
    fn observer(&self) -> ZenohArgs {
        match &self.certs {
            Some(dir) => ZenohArgs {
                zenoh_config: Some(dir.join("reader-launch.json5")),
                connect: vec![self.endpoint.clone()],
                ..Default::default()
            },
            None => ZenohArgs { insecure: true, ..Default::default() },
        }
    }
}

/// Issues every identity of the launch (its routers, leaders, agents with their nodes, two
/// readers) into `dir`. `sites`: each emulated host's address (its router `router-h<k>`
/// listens there); none: one router, `router-hub`, on loopback.
fn issue_identities(
    dir: &std::path::Path,
    swarm: &str,
    leaders: usize,
    hosts: &[Vec<String>],
    sites: &[String],
) -> Result<()> {
    let ca = Authority::init(dir, swarm)?;
    let ep = ["quic/127.0.0.1:0".to_string()];
    if sites.is_empty() {
        let names = ["localhost".to_string(), "127.0.0.1".to_string()];
        ca.issue(&Identity::new(AuthRole::Router, "hub", &[]), &names, &ep, 30)?;
    }
    for (k, ip) in sites.iter().enumerate() {
        let id = Identity::new(AuthRole::Router, &format!("h{k}"), &[]);
        ca.issue(&id, std::slice::from_ref(ip), &[format!("quic/{ip}:{SITE_PORT}")], 30)?;
    }
    let mut ids: Vec<Identity> =
        (0..leaders).map(|k| Identity::new(AuthRole::Leader, &format!("leader-{k}"), &[])).collect();
    ids.extend(hosts.iter().enumerate().map(|(k, nodes)| Identity::new(AuthRole::Agent, &format!("{k:03}"), nodes)));
    ids.extend(["launch", "watch"].iter().map(|r| Identity::new(AuthRole::Reader, r, &[])));
    for i in &ids {
        ca.issue(i, &[], &ep, 30)?;
    }
    Ok(())
}

/// The port each emulated host's router listens on (QUIC), at its host's address.
const SITE_PORT: u16 = 7448;

/// Starts the router of `dir` (on `listen` when given, else where it was issued to) and waits
/// for the endpoint it listens on.
fn start_router(
    exe: &std::path::Path,
    name: &str,
    dir: &std::path::Path,
    listen: Option<&str>,
    log_dir: &std::path::Path,
) -> Result<(Proc, String)> {
    start_router_on(None, exe, name, &dir.join("router-hub.json5"), listen, &[], log_dir)
}

/// [`start_router`] of the configuration `config`, on emulated host `on` when given, linked to
/// the routers `connect`.
fn start_router_on(
    on: Option<(&EmulatedHosts, usize)>,
    exe: &std::path::Path,
    name: &str,
    config: &std::path::Path,
    listen: Option<&str>,
    connect: &[String],
    log_dir: &std::path::Path,
) -> Result<(Proc, String)> {
    let mut args = vec!["router".to_string(), "--zenoh-config".into(), config.display().to_string()];
    if let Some(l) = listen {
        args.extend(["--listen".into(), l.to_string()]);
    }
    for c in connect {
        args.extend(["--connect".into(), c.clone()]);
    }
    let mut p = spawn_on(on, exe, name, &args, log_dir)?;
    let out = log_dir.join(format!("{name}.out"));
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        let text = std::fs::read_to_string(&out).unwrap_or_default();
        if let Some(l) = text.lines().find(|l| l.contains("listening on")) {
            let ep = l.rsplit("listening on ").next().unwrap_or("").split(',').next().unwrap_or("").trim();
            return Ok((p, ep.to_string()));
        }
        if let Ok(Some(status)) = p.child.try_wait() {
            let log = std::fs::read_to_string(log_dir.join(format!("{name}.log"))).unwrap_or_default();
            bail!("the router exited ({status}) before it listened:\n{log}");
        }
        if Instant::now() > deadline {
            let _ = p.child.kill();
            bail!("the router did not listen within 20 s (log: {})", log_dir.join(format!("{name}.log")).display());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn truth_of(world: &World) -> Vec<TruthRecord> {
    world.truth().into_iter().filter_map(|r| if let Record::Truth(t) = r { Some(t) } else { None }).collect()
}

struct Proc {
    name: String,
    child: Child,
    /// Killed by the launch itself (a drill), not a fault.
    killed: bool,
    /// Seen exited (with its status) or stopped (SIGSTOP) by the supervision.
    exited: Option<String>,
    stopped: bool,
}

impl Proc {
    /// Its resident memory (MiB), from `/proc` (Linux).
    fn rss_mib(&self) -> Option<f64> {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.child.id())).ok()?;
        let kb: f64 = status.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb / 1024.0)
    }

    /// Whether it is stopped (SIGSTOP, or traced), from `/proc` (Linux).
    fn is_stopped(&self) -> bool {
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{}/stat", self.child.id())) else { return false };
        // the state follows the command's closing parenthesis
        stat.rsplit_once(')').and_then(|(_, rest)| rest.split_whitespace().next()).is_some_and(|s| s == "T" || s == "t")
    }
}

/// Sends `sig` (STOP, CONT) to `pid` with kill(1).
fn signal(pid: u32, sig: &str) {
    if let Err(e) = Command::new("kill").arg(format!("-{sig}")).arg(pid.to_string()).status() {
        tracing::warn!(pid, sig, error = %e, "could not signal the process");
    }
}

/// The supervision of a launch's processes: each that exited without being told to, or stopped,
/// is reported as it happens and in the summary.
fn supervise(procs: &mut Procs, elapsed: Duration) {
    for p in procs.0.iter_mut().filter(|p| !p.killed) {
        if p.exited.is_none() {
            if let Ok(Some(status)) = p.child.try_wait() {
                eprintln!("launch: {} exited ({status}) at {:.1} s", p.name, elapsed.as_secs_f64());
                p.exited = Some(status.to_string());
                continue;
            }
            let stopped = p.is_stopped();
            if stopped && !p.stopped {
                eprintln!("launch: {} is stopped (SIGSTOP) at {:.1} s", p.name, elapsed.as_secs_f64());
            } else if !stopped && p.stopped {
                eprintln!("launch: {} runs again at {:.1} s", p.name, elapsed.as_secs_f64());
            }
            p.stopped = stopped;
        }
    }
}

/// The children of a launch; every one is stopped (stdin closed, then killed) on drop.
struct Procs(Vec<Proc>);

impl Procs {
    /// Stops every process (stdin closed; killed after 5 s) and returns those that exited
    /// with an error when told to stop (a leader whose recording failed), not counting those a
    /// drill killed or that had exited before.
    fn stop(&mut self) -> Vec<String> {
        for p in &mut self.0 {
            drop(p.child.stdin.take());
        }
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut failed = Vec::new();
        for p in &mut self.0 {
            loop {
                match p.child.try_wait() {
                    Ok(Some(status)) => {
                        if !status.success() && !p.killed && p.exited.is_none() {
                            failed.push(format!("{} ({status})", p.name));
                        }
                        p.exited.get_or_insert_with(|| status.to_string());
                        break;
                    }
                    Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(20)),
                    _ => {
                        tracing::warn!(process = %p.name, "did not stop in time: killed");
                        let _ = p.child.kill();
                        let _ = p.child.wait();
                        p.exited.get_or_insert_with(|| "killed at the end".into());
                        break;
                    }
                }
            }
        }
        failed
    }
}

/// Every child is stopped on drop (an error return, Ctrl-C), as [`Procs::stop`] does.
impl Drop for Procs {
    fn drop(&mut self) {
        self.stop();
    }
}

fn spawn(exe: &std::path::Path, name: &str, args: &[String], log_dir: &std::path::Path) -> Result<Proc> {
    spawn_on(None, exe, name, args, log_dir)
}

/// [`spawn`] on emulated host `on` (its network namespace and CPU quota) when given.
fn spawn_on(
    on: Option<(&EmulatedHosts, usize)>,
    exe: &std::path::Path,
    name: &str,
    args: &[String],
    log_dir: &std::path::Path,
) -> Result<Proc> {
    let log = std::fs::File::create(log_dir.join(format!("{name}.log")))?;
    let out = std::fs::File::create(log_dir.join(format!("{name}.out")))?;
    let mut command = match on {
        Some((hosts, h)) => hosts.command(h, exe),
        None => Command::new(exe),
    };
    let child = command
        .args(args)
        .stdin(Stdio::piped())
        .stdout(out)
        .stderr(log)
        .env("RUST_LOG", std::env::var("RUST_LOG").unwrap_or_else(|_| "info".into()))
        .spawn()
        .with_context(|| format!("starting {name}"))?;
    let mut p = Proc { name: name.into(), child, killed: false, exited: None, stopped: false };
    if let Some((hosts, h)) = on {
        if let Err(e) = hosts.confine(h, p.child.id()) {
            let _ = p.child.kill();
            return Err(e.context(format!("{name}: its host's CPU quota")));
        }
    }
    Ok(p)
}

/// Rounds of measurements kept beyond the window, per node.
const HISTORY_SLACK_ROUNDS: usize = 8;

/// A sampled map's median error and the measurements of the window it was solved from.
struct Snapshot {
    live_median_m: f64,
    batches: Vec<Arc<MeasBatch>>,
}

/// The batches of the window that ends at `round` (shared: taken while the reading loop waits).
fn window_batches(g: &Observed, round: u64, window: usize) -> Vec<Arc<MeasBatch>> {
    g.history
        .values()
        .flat_map(|h| h.iter().filter(|b| b.round + window as u64 > round && b.round <= round))
        .cloned()
        .collect()
}

#[derive(Default)]
struct Observed {
    /// Recent batches per node (for the offline comparison).
    history: HashMap<String, VecDeque<Arc<MeasBatch>>>,
    lost: Vec<String>,
    term_leader: String,
    /// The schedule length of each round a table came for (latency model).
    round_latency_ms: BTreeMap<u64, f64>,
    stats: WireStats,
    /// When each table came over zenoh, and when its term (epoch, aggregator) changed.
    table_seen: Vec<Instant>,
    term_changes: Vec<(Instant, u64, String)>,
}

impl Observed {
    /// A message the launch's own session received: measurements into the history (a little
    /// beyond the window: the map being sampled lags the newest batches), a pose table's lost
    /// nodes, aggregator and round latency.
    fn take(&mut self, key: &str, message: Decoded, window: usize) {
        match self.stats.count(key, message) {
            Some(Message::Measurements(b)) => self.remember(b, window),
            Some(Message::MeasBundle(m)) => m.batches.into_iter().for_each(|b| self.remember(b, window)),
            Some(Message::Poses(t)) => {
                self.lost = t.lost;
                self.table_seen.push(Instant::now());
                if self.term_changes.last().is_none_or(|(_, e, l)| (*e, l) != (t.term.epoch, &t.term.leader)) {
                    self.term_changes.push((Instant::now(), t.term.epoch, t.term.leader.clone()));
                }
                self.term_leader = t.term.leader;
                self.round_latency_ms.insert(t.round, t.round_latency_ms);
            }
            _ => {}
        }
    }

    fn remember(&mut self, b: MeasBatch, window: usize) {
        let h = self.history.entry(b.node.clone()).or_default();
        // a node in a halo is published once more for each subgraph that shares it
        if h.iter().any(|o| o.round == b.round) {
            return;
        }
        h.push_back(Arc::new(b));
        while h.len() > window.max(1) + HISTORY_SLACK_ROUNDS {
            h.pop_front();
        }
    }
}

/// The JSON object a log line carries as `name={…}` (a leader's `leader stopped` line has
/// `counters` and `wire`); `None` when the line has no such field.
pub fn logged_json(line: &str, name: &str) -> Option<serde_json::Value> {
    let at = line.find(&format!(" {name}="))? + name.len() + 2;
    serde_json::Deserializer::from_str(&line[at..]).into_iter::<serde_json::Value>().next()?.ok()
}

pub fn run(a: LaunchArgs) -> Result<()> {
    let world = Arc::new(World::new(&scenario_config(&a.scenario)?)?);
    let truth = truth_of(&world);
    let n = world.node_count();
    if a.leaders == 0 {
        bail!("--leaders must be at least 1");
    }
    // one process per node up to 64 nodes, else 16 processes (each a zenoh peer: a full mesh
    // of many processes costs more than it shows)
    let per = a.nodes_per_agent.unwrap_or(if n <= 64 { 1 } else { n.div_ceil(16) }).max(1);
    let swarm = format!("launch-{}", std::process::id());
    let keys = Keys::new(&swarm)?;
    // the swarm name (unique per launch) isolates the shared-memory service; a unique iceoryx2
    // prefix would leave its global segment behind
    let prefix = "iox2_".to_string();
    let log_dir = std::env::temp_dir().join(format!("swarmloc-{swarm}"));
    std::fs::create_dir_all(&log_dir)?;
    let exe = std::env::current_exe()?;

    let stop = stop_signal(false);
    let hosts: Vec<Vec<String>> = (0..n).step_by(per).map(|s| world.ids[s..(s + per).min(n)].to_vec()).collect();
    // emulated hosts first: dropped last, once every process on them has stopped
    let sites = if a.hosts > 1 {
        if a.insecure {
            bail!("--hosts needs TLS: --insecure is for loopback only");
        }
        if a.restart_router_at.is_some() {
            bail!("--restart-router-at restarts the one router: not with --hosts");
        }
        let cores = std::thread::available_parallelism().map_or(1, |c| c.get()) as f64;
        let cpus = a.host_cpus.unwrap_or(cores / a.hosts as f64);
        if !(cpus.is_finite() && cpus > 0.0) {
            bail!("--host-cpus must be a positive number of cores");
        }
        Some(EmulatedHosts::create(std::process::id(), a.hosts, cpus)?)
    } else {
        None
    };
    let host_of = |k: usize| sites.as_ref().map(|s| (s, k % s.count()));
    let mut infra = Procs(Vec::new());
    let (hub, mut transport) = if a.insecure {
        let t = ZenohTransport::open(&ZenohArgs { insecure: true, ..Default::default() })?;
        let endpoint = t.locators().into_iter().next().context("the launch session has no locator")?;
        (Hub { endpoint, sites: Vec::new(), certs: None }, t)
    } else {
        let dir = log_dir.join("certs");
        let addresses: Vec<String> =
            sites.as_ref().map_or(Vec::new(), |s| (0..s.count()).map(|h| s.address(h)).collect());
        issue_identities(&dir, &swarm, a.leaders, &hosts, &addresses)?;
        let mut endpoints = Vec::new();
        match &sites {
            None => {
                let (router, endpoint) = start_router(&exe, "router", &dir, None, &log_dir)?;
                infra.0.push(router);
                endpoints.push(endpoint);
            }
            Some(s) => {
                // each host's router, linked to the first host's (a star of sites)
                for h in 0..s.count() {
                    let config = dir.join(format!("router-h{h}.json5"));
                    let link: Vec<String> = endpoints.first().cloned().into_iter().collect();
                    let name = format!("router-h{h}");
                    let (router, _) = start_router_on(Some((s, h)), &exe, &name, &config, None, &link, &log_dir)?;
                    infra.0.push(router);
                    endpoints.push(format!("quic/{}:{SITE_PORT}", s.address(h)));
                }
            }
        }
        let sites = if endpoints.len() > 1 { endpoints.clone() } else { Vec::new() };
        let hub = Hub { endpoint: endpoints[0].clone(), sites, certs: Some(dir) };
        let t = ZenohTransport::open(&hub.observer())?;
        (hub, t)
    };
    let mut observed = Observed::default();
    let leader_cfg = config_or_default::<LeaderConfig>(a.leader_config.as_deref())?;
    let window = leader_cfg.window_rounds;
    // the measurements of the swarm's own nodes (single batches) and hosts (bundles), the only
    // ones worth decoding for the offline comparison (a rogue peer's are not)
    let senders: std::collections::HashSet<String> = (0..n)
        .map(|i| world.ids[i].clone())
        .chain((0..n).step_by(per).map(|start| format!("host-{}", world.ids[start])))
        .collect();
    // (every measurement key: planned nodes' batches go under their subgraphs)
    let meas_keys = keys.clone();
    transport.subscribe_gated(
        &keys.meas_any(),
        Arc::new(move |key: &str| !meas_keys.is_meas(key) || senders.contains(Keys::last_chunk(key))),
    )?;
    transport.subscribe(&keys.poses())?;
    let common = |extra: &[String], stem: &str, host: usize| -> Vec<String> {
        let mut v = extra.to_vec();
        v.extend(["--swarm".into(), swarm.clone(), "--stop-on-stdin-eof".into()]);
        v.extend(hub.args_on(stem, host));
        v
    };
    let mut procs = Procs(Vec::new());
    // round 0 starts once every process had time to join
    let epoch = now_us() + 1_500_000;
    for k in 0..a.leaders {
        let id = format!("leader-{k}");
        let mut args = vec!["leader".to_string(), "--id".into(), id.clone(), "--shm-prefix".into(), prefix.clone()];
        args.extend(["--epoch-us".into(), epoch.to_string()]);
        if let Some(c) = &a.leader_config {
            args.extend(["--config".into(), c.display().to_string()]);
        }
        if let Some(d) = &a.record {
            args.extend(["--record".into(), d.display().to_string()]);
        }
        let on = host_of(k);
        let host = on.map_or(0, |(_, h)| h);
        procs.0.push(spawn_on(on, &exe, &id, &common(&args, &format!("leader-{id}"), host), &log_dir)?);
    }
    let mut agent_of_node = HashMap::new();
    for (k, start) in (0..n).step_by(per).enumerate() {
        let end = (start + per).min(n);
        let mut args = vec!["agent".to_string()];
        args.extend(a.scenario.to_args());
        args.extend([
            "--host".into(),
            format!("{start}..{end}"),
            "--epoch-us".into(),
            epoch.to_string(),
            "--period-ms".into(),
            a.period_ms.to_string(),
        ]);
        for i in start..end {
            agent_of_node.insert(world.ids[i].clone(), procs.0.len());
        }
        let on = host_of(k);
        let host = on.map_or(0, |(_, h)| h);
        let stem = format!("agent-{k:03}");
        procs.0.push(spawn_on(on, &exe, &stem, &common(&args, &stem, host), &log_dir)?);
    }
    let agents = procs.0.len() - a.leaders;
    eprintln!(
        "launch: swarm '{swarm}', {n} nodes in {agents} agent processes, {} leaders, {} ms rounds, {:.0} s (logs: {})",
        a.leaders,
        a.period_ms,
        a.duration.as_secs_f64(),
        log_dir.display()
    );
    eprintln!(
        "launch: watch with `swarmloc watch --swarm {swarm} {}` (or `--local`)",
        hub.args("reader-watch").join(" ")
    );
    if let Some(dir) = &hub.certs {
        eprintln!("launch: a router with mutual TLS and access control; identities in {}", dir.display());
    }
    if let Some(s) = &sites {
        eprintln!(
            "launch: {} emulated hosts of {:.2} cores each (network namespaces {}..{}); leader k and agent process k on host k mod {}",
            s.count(),
            s.cpus,
            s.address(0),
            s.address(s.count() - 1),
            s.count()
        );
    }

    let reader = PoseTableReader::new(Some(&prefix), &keys.shm_service())?;
    let started = Instant::now();
    let mut e2e_ms: Vec<f64> = Vec::new();
    // ...of the tables read from STEADY_AFTER_S after the first one on (the cold start and the
    // first plans are over: their latency is "first pose after")
    let mut e2e_steady_ms: Vec<f64> = Vec::new();
    let mut last_round = None;
    let mut last_table: Option<LocalTable> = None;
    let mut last_print = Instant::now();
    let mut first_pose_s = None;
    let mut leader_killed: Option<(Instant, u64)> = None;
    let mut failover_s = None;
    // the aggregator stopped: when, its process, the epoch then; and when another took over
    let mut leader_stopped: Option<(Instant, usize, u64)> = None;
    let mut resumed = false;
    let mut stop_failover_s = None;
    // the router killed (when), started again (when); the watch reader stopped (when)
    let mut router_killed: Option<Instant> = None;
    let mut router_restarted: Option<Instant> = None;
    let mut watch_stopped: Option<Instant> = None;
    let mut watch_resumed = false;
    if a.restart_router_at.is_some() && hub.certs.is_none() {
        bail!("--restart-router-at needs the router: it is launch's own session with --insecure");
    }
    let mut watcher = match a.stop_watch_at {
        Some(_) => {
            let mut args = vec!["watch".to_string(), "--swarm".into(), swarm.clone(), "--json".into()];
            args.extend(["--timeout".into(), "60s".into(), "--stop-on-stdin-eof".into()]);
            args.extend(hub.args("reader-watch"));
            Some(spawn(&exe, "watch", &args, &log_dir)?)
        }
        None => None,
    };
    let mut agent_killed: Option<(Instant, String)> = None;
    let mut lost_s = None;
    let mut tables = 0usize;
    // when each table was read, the longest wait between two, and poses that were not finite
    let mut table_times: Vec<Instant> = Vec::new();
    let mut nonfinite_poses = 0usize;
    let mut last_supervised = Instant::now();
    // the rogue peer (`swarmloc rogue`), started at --hostile-from; each leader's resident
    // memory when the attack began, and its largest since
    let mut rogue: Option<Proc> = None;
    let mut rss_at_attack: Vec<Option<f64>> = Vec::new();
    let mut rss_max: Vec<f64> = vec![0.0; a.leaders];
    // (median, p90) of the current map, once a second
    let mut samples: Vec<(f64, f64)> = Vec::new();
    // the measurements some of those maps were solved from, to be solved offline afterwards:
    // every sample for small swarms, about ten over the run for large ones (memory)
    let snapshot_every = if n <= 64 { 1 } else { (a.duration.as_secs() / 10).max(1) as usize };
    let mut snapshots: Vec<Snapshot> = Vec::new();
    while started.elapsed() < a.duration + Duration::from_millis(1500) && !stop.load(Ordering::Relaxed) {
        for e in transport.recv(Duration::from_millis(1)) {
            if let Event::Message { key, message } = e {
                observed.take(&key, message, window);
            }
        }
        // the rogue listens a second before it attacks
        let rogue_start = a.hostile_from.saturating_sub(Duration::from_secs(1));
        if a.hostile > 0.0 && rogue.is_none() && started.elapsed() >= rogue_start {
            let attack = a.duration.saturating_sub(a.hostile_from);
            let args = vec![
                "rogue".to_string(),
                "--rate".into(),
                a.hostile.to_string(),
                "--duration".into(),
                format!("{}ms", attack.as_millis()),
                "--swarm".into(),
                swarm.clone(),
                "--stop-on-stdin-eof".into(),
                "--nodes".into(),
                world.ids.join(","),
                "--leaders".into(),
                (0..a.leaders).map(|k| format!("leader-{k}")).collect::<Vec<_>>().join(","),
            ];
            let mut args = args;
            match (&hub.certs, a.hostile_as.as_str()) {
                // a stranger: a plain client of the router's endpoint, without a certificate
                (Some(_), "stranger") => {
                    args.extend(["--mode".into(), "client".into(), "--connect".into(), hub.endpoint.clone()]);
                    args.push("--insecure".into());
                }
                _ => args.extend(hub.args("agent-000")),
            }
            eprintln!(
                "launch: a rogue peer attacks with {:.0} hostile messages per second from {:.0} s",
                a.hostile,
                a.hostile_from.as_secs_f64()
            );
            let mut p = spawn(&exe, "rogue", &args, &log_dir)?;
            p.killed = true; // it ends by itself
            rogue = Some(p);
        }
        if rogue.is_some() && rss_at_attack.is_empty() && started.elapsed() >= a.hostile_from {
            rss_at_attack = procs.0[..a.leaders].iter().map(Proc::rss_mib).collect();
        }
        if last_supervised.elapsed() >= Duration::from_millis(250) {
            last_supervised = Instant::now();
            supervise(&mut procs, started.elapsed());
            supervise(&mut infra, started.elapsed());
            if !rss_at_attack.is_empty() {
                for (m, p) in rss_max.iter_mut().zip(&procs.0[..a.leaders]) {
                    *m = m.max(p.rss_mib().unwrap_or(0.0));
                }
            }
        }
        if let Some(t) = reader.latest()? {
            if last_round != Some(t.header.round)
                || last_table.as_ref().is_none_or(|l| l.header.epoch != t.header.epoch)
            {
                last_round = Some(t.header.round);
                tables += 1;
                table_times.push(Instant::now());
                nonfinite_poses +=
                    t.records().iter().filter(|p| ![p.x, p.y, p.z].iter().all(|v| v.is_finite())).count();
                first_pose_s.get_or_insert(started.elapsed().as_secs_f64());
                if t.header.oldest_sent_unix_us > 0 {
                    let e2e = t.read_unix_us.saturating_sub(t.header.oldest_sent_unix_us) as f64 / 1000.0;
                    e2e_ms.push(e2e);
                    if first_pose_s.is_some_and(|f| started.elapsed().as_secs_f64() >= f + STEADY_AFTER_S) {
                        e2e_steady_ms.push(e2e);
                    }
                }
                if let Some((at, epoch)) = leader_killed {
                    if failover_s.is_none() && t.header.epoch > epoch {
                        failover_s = Some(at.elapsed().as_secs_f64());
                    }
                }
                if let Some((at, _, epoch)) = leader_stopped {
                    if stop_failover_s.is_none() && t.header.epoch > epoch {
                        stop_failover_s = Some(at.elapsed().as_secs_f64());
                    }
                }
                last_table = Some(t);
            }
        }
        let elapsed = started.elapsed();
        if let (Some(k), None) = (a.kill_leader_at, leader_killed) {
            if elapsed >= k {
                let epoch = last_table.as_ref().map_or(0, |t| t.header.epoch);
                let g = &observed;
                let name = if g.term_leader.is_empty() { "leader-0".to_string() } else { g.term_leader.clone() };
                if let Some(p) = procs.0.iter_mut().find(|p| p.name == name) {
                    p.killed = true;
                    let _ = p.child.kill();
                    let _ = p.child.wait();
                    eprintln!("launch: killed the aggregator {name} (SIGKILL) at {:.1} s", elapsed.as_secs_f64());
                }
                leader_killed = Some((Instant::now(), epoch));
            }
        }
        if let (Some(k), None) = (a.stop_leader_at, leader_stopped) {
            if elapsed >= k {
                let epoch = last_table.as_ref().map_or(0, |t| t.header.epoch);
                let name =
                    if observed.term_leader.is_empty() { "leader-0".to_string() } else { observed.term_leader.clone() };
                if let Some(i) = procs.0.iter().position(|p| p.name == name) {
                    signal(procs.0[i].child.id(), "STOP");
                    eprintln!("launch: stopped the aggregator {name} (SIGSTOP) at {:.1} s", elapsed.as_secs_f64());
                    leader_stopped = Some((Instant::now(), i, epoch));
                }
            }
        }
        if let (Some((at, i, _)), false) = (leader_stopped, resumed) {
            if at.elapsed() >= a.stop_for {
                signal(procs.0[i].child.id(), "CONT");
                eprintln!("launch: resumed {} (SIGCONT) at {:.1} s", procs.0[i].name, elapsed.as_secs_f64());
                resumed = true;
            }
        }
        if let (Some(k), None, Some(_)) = (a.restart_router_at, router_killed, &hub.certs) {
            if elapsed >= k {
                if let Some(r) = infra.0.iter_mut().find(|p| p.exited.is_none() && !p.killed) {
                    r.killed = true;
                    let _ = r.child.kill();
                    let _ = r.child.wait();
                }
                eprintln!("launch: killed the router (SIGKILL) at {:.1} s", elapsed.as_secs_f64());
                router_killed = Some(Instant::now());
            }
        }
        if let (Some(at), None, Some(dir)) = (router_killed, router_restarted, &hub.certs) {
            if at.elapsed() >= a.router_down_for {
                let (r, ep) = start_router(&exe, "router-2", dir, Some(&hub.endpoint), &log_dir)?;
                eprintln!("launch: started the router again on {ep} at {:.1} s", started.elapsed().as_secs_f64());
                infra.0.push(r);
                router_restarted = Some(Instant::now());
            }
        }
        if let (Some(k), None, Some(w)) = (a.stop_watch_at, watch_stopped, &watcher) {
            if elapsed >= k {
                signal(w.child.id(), "STOP");
                eprintln!("launch: stopped the watch reader (SIGSTOP) at {:.1} s", elapsed.as_secs_f64());
                watch_stopped = Some(Instant::now());
            }
        }
        if let (Some(at), false, Some(w)) = (watch_stopped, watch_resumed, &watcher) {
            if at.elapsed() >= a.stop_for {
                signal(w.child.id(), "CONT");
                eprintln!("launch: resumed the watch reader (SIGCONT) at {:.1} s", elapsed.as_secs_f64());
                watch_resumed = true;
            }
        }
        if let (Some(k), None) = (a.kill_agent_at, &agent_killed) {
            if elapsed >= k {
                let victim = world.ids[n / 2].clone();
                if let Some(&pi) = agent_of_node.get(&victim) {
                    procs.0[pi].killed = true;
                    let _ = procs.0[pi].child.kill();
                    let _ = procs.0[pi].child.wait();
                    eprintln!(
                        "launch: killed {} (hosting {victim}) at {:.1} s",
                        procs.0[pi].name,
                        elapsed.as_secs_f64()
                    );
                }
                agent_killed = Some((Instant::now(), victim));
            }
        }
        if let (Some((at, victim)), None) = (&agent_killed, lost_s) {
            if observed.lost.contains(victim) {
                lost_s = Some(at.elapsed().as_secs_f64());
            }
        }
        if last_print.elapsed() >= Duration::from_secs(1) {
            last_print = Instant::now();
            let s = summary(&truth, last_table.as_ref());
            if let (Some(_), Some(r)) = (&last_table, last_round) {
                samples.push((s.1.median_3d_m, s.1.p90_3d_m));
                if samples.len().is_multiple_of(snapshot_every) {
                    let g = &observed;
                    snapshots.push(Snapshot { live_median_m: s.1.median_3d_m, batches: window_batches(g, r, window) });
                }
            }
            eprintln!(
                "  t={:5.1}s round {:>5}  localized {:>5}/{n}  median {:6.2} m  p90 {:6.2} m  e2e p50 {:6.1} ms p99 {:6.1} ms",
                elapsed.as_secs_f64(),
                last_round.map_or("-".into(), |r| r.to_string()),
                s.0,
                s.1.median_3d_m,
                s.1.p90_3d_m,
                pct(&e2e_ms, 0.5),
                pct(&e2e_ms, 0.99),
            );
        }
    }
    let interrupted = stop.load(Ordering::Relaxed);
    supervise(&mut procs, started.elapsed());
    supervise(&mut infra, started.elapsed());
    let all = || procs.0.iter().chain(&infra.0);
    let exited: Vec<String> = all().filter_map(|p| p.exited.as_ref().map(|s| format!("{} ({s})", p.name))).collect();
    let stopped: Vec<String> = all().filter(|p| p.stopped).map(|p| p.name.clone()).collect();
    let mut failed_at_stop = procs.stop();
    failed_at_stop.extend(infra.stop());
    if let Some(mut w) = watcher.take() {
        drop(w.child.stdin.take());
        let _ = w.child.kill();
        let _ = w.child.wait();
    }
    // the router drill: tables over zenoh again after the restart, and one term from then on
    let g = &observed;
    let router_tables_s =
        router_restarted.and_then(|r| g.table_seen.iter().find(|&&t| t > r).map(|t| (*t - r).as_secs_f64()));
    let router_one_term_s = router_restarted
        .map(|r| g.term_changes.iter().rev().find(|c| c.0 > r).map_or(0.0, |c| (c.0 - r).as_secs_f64()));
    // the stopped watch: the longest wait for a table (shared memory) while it was stopped
    let watch_gap_s = watch_stopped.map(|w| {
        let until = w + a.stop_for;
        let mut t: Vec<Instant> = table_times.iter().copied().filter(|&t| t >= w && t <= until).collect();
        t.insert(0, w);
        t.push(until.min(started + a.duration));
        t.windows(2).map(|p| p[1].saturating_duration_since(p[0]).as_secs_f64()).fold(0.0, f64::max)
    });
    // the longest wait for a table after the first one, the end of the run included
    let run_end = started + a.duration.min(started.elapsed());
    let mut gaps: Vec<Instant> = table_times.clone();
    gaps.push(run_end.max(table_times.last().copied().unwrap_or(run_end)));
    let longest_gap_s = gaps.windows(2).map(|w| (w[1] - w[0]).as_secs_f64()).fold(0.0, f64::max);
    // tables per second from --hostile-from on (under attack, when there is one): the fewest in
    // any whole second, and the mean
    let attack_from = started + a.hostile_from;
    let attack_seconds = a.duration.saturating_sub(a.hostile_from).as_secs();
    let tables_per_s_mean = (attack_seconds > 1).then(|| {
        let to = attack_from + Duration::from_secs(attack_seconds);
        table_times.iter().filter(|&&t| t >= attack_from && t < to).count() as f64 / attack_seconds as f64
    });
    let tables_per_s_min = (attack_seconds > 1).then(|| {
        (1..attack_seconds)
            .map(|k| {
                let (from, to) = (attack_from + Duration::from_secs(k - 1), attack_from + Duration::from_secs(k));
                table_times.iter().filter(|&&t| t >= from && t < to).count()
            })
            .min()
            .unwrap_or(0)
    });
    let rss_growth_mib =
        rss_at_attack.iter().zip(&rss_max).filter_map(|(a, m)| a.map(|a| m - a)).fold(f64::NAN, f64::max);
    drop(procs);
    let attacked = rogue.is_some();
    // the rogue's own count, from its output
    let hostile_sent = rogue.take().map_or(0, |mut r| {
        drop(r.child.stdin.take());
        let _ = r.child.wait();
        std::fs::read_to_string(log_dir.join("rogue.out"))
            .ok()
            .and_then(|o| o.split_whitespace().find_map(|w| w.strip_prefix("sent=")?.parse::<u64>().ok()))
            .unwrap_or(0)
    });
    // the same measurements, solved offline
    let g = &observed;
    let (localized, last, last_errors) = summary(&truth, last_table.as_ref());
    // the map now (the table is at hand), its error after the run's figures print
    let plotted = match (&a.plot, last_table.is_some()) {
        (Some(path), true) => {
            let title = format!("the last shared map of '{}'", a.scenario.preset);
            crate::plot::write_plot(path, &title, &truth, &last_errors, &last)
        }
        _ => Ok(()),
    };
    // the run's figures: the median over the once-a-second samples of the map (the last map
    // alone can be a transient)
    let run_median = pct(&samples.iter().map(|s| s.0).collect::<Vec<_>>(), 0.5);
    let run_p90 = pct(&samples.iter().map(|s| s.1).collect::<Vec<_>>(), 0.5);
    // the leaders' settings (with edge selection, the NLOS cap of their fused windows)
    let offline_cfg = leader_cfg.fused_solver();
    let solve_offline = |batches: &[Arc<MeasBatch>]| {
        let recs: Vec<Record> = batches.iter().flat_map(|b| b.records()).collect();
        let net = Network::from_records(&recs, &offline_cfg.measurement);
        let t0 = Instant::now();
        let sol = solve(&net, &offline_cfg, &mut Quiet);
        (evaluate(&truth, &pose_records(&net, &sol, 0.0)).0, t0.elapsed().as_secs_f64())
    };
    let offline = last_round.map(|r| solve_offline(&window_batches(g, r, window)));
    // paired: each sampled map against the offline solve of the window it was solved from
    let mut paired: Vec<(f64, f64)> = Vec::new();
    let progress = crate::progress::bar(snapshots.len() as u64, "launch: the sampled windows solved offline");
    for snap in &snapshots {
        let (e, _) = solve_offline(&snap.batches);
        paired.push((snap.live_median_m, e.median_3d_m));
        progress.inc(1);
    }
    progress.finish_and_clear();
    let paired_live = pct(&paired.iter().map(|p| p.0).collect::<Vec<_>>(), 0.5);
    let paired_offline = pct(&paired.iter().map(|p| p.1).collect::<Vec<_>>(), 0.5);
    let g = &observed;
    let dropped = g.stats.dropped();
    // mean over the rounds (full rounds included), and the longest: a full round's
    let latencies: Vec<f64> = g.round_latency_ms.values().copied().collect();
    let rl = latencies.iter().sum::<f64>() / latencies.len() as f64;
    let rl_full = latencies.iter().copied().fold(f64::NAN, f64::max);
    tracing::info!(nodes = g.history.len(), received = g.stats.received, "observed measurements");
    drop(transport);
    // each leader's subgraph solves, from the counters it logged when it stopped
    let solving: Vec<LeaderSolving> =
        (0..a.leaders).filter_map(|k| subgraph_solving(&log_dir, &format!("leader-{k}"))).collect();
    // the leaders solve side by side: a round's subgraphs take the slowest leader's mean
    let solving_ms = solving.iter().map(|s| s.mean_ms).fold(f64::NAN, f64::max);
    // every table's stitch, by whichever leader aggregated it
    let stitch_ms: Vec<f64> = solving.iter().flat_map(|s| s.stitch_us.iter().map(|&us| us as f64 / 1e3)).collect();
    let rounds_run = (a.duration.as_secs_f64() * 1000.0 / a.period_ms.max(1) as f64).max(1.0);
    let share_max = solving.iter().filter_map(LeaderSolving::inbound_share).fold(f64::NAN, f64::max);
    let (stitch_p50, stitch_p99) =
        if stitch_ms.is_empty() { (f64::NAN, f64::NAN) } else { (pct(&stitch_ms, 0.5), pct(&stitch_ms, 0.99)) };
    let healthy = exited.is_empty()
        && failed_at_stop.is_empty()
        && longest_gap_s <= a.max_table_gap.as_secs_f64()
        && nonfinite_poses == 0;
    if !interrupted && tables > 0 && healthy && !a.keep_logs {
        let _ = std::fs::remove_dir_all(&log_dir);
    }
    let e2e50 = pct(&e2e_ms, 0.5);
    let e2e99 = pct(&e2e_ms, 0.99);
    let (steady50, steady99) = (pct(&e2e_steady_ms, 0.5), pct(&e2e_steady_ms, 0.99));
    println!("\nlaunch summary ({} s, {} tables read over iceoryx2)", a.duration.as_secs_f64(), tables);
    let rows = vec![
        vec!["nodes".into(), n.to_string()],
        vec!["localized".into(), localized.to_string()],
        vec!["median error (live, over the run)".into(), format!("{run_median:.2} m")],
        vec!["p90 error (live, over the run)".into(), format!("{run_p90:.2} m")],
        vec!["median error (last map)".into(), format!("{:.2} m", last.median_3d_m)],
        vec![
            "median error (offline, the last map's measurements)".into(),
            offline.as_ref().map_or("-".into(), |(e, s)| format!("{:.2} m ({:.2} s)", e.median_3d_m, s)),
        ],
        vec![
            format!("median error, {} sampled maps: live / offline, same measurements", paired.len()),
            format!(
                "{paired_live:.2} / {paired_offline:.2} m (live {:+.1} %)",
                100.0 * (paired_live / paired_offline - 1.0)
            ),
        ],
        vec![
            "round latency (schedule model): mean / full round".into(),
            format!("{rl:.0} / {rl_full:.0} ms ({:.0} %)", 100.0 * rl / rl_full),
        ],
        vec!["e2e latency p50 / p99".into(), format!("{e2e50:.1} / {e2e99:.1} ms")],
        vec![
            format!("e2e latency p50 / p99, from {STEADY_AFTER_S:.0} s after the first pose"),
            format!("{steady50:.1} / {steady99:.1} ms"),
        ],
        vec![
            "aggregator's stitch per table p50 / p99".into(),
            format!("{stitch_p50:.2} / {stitch_p99:.2} ms ({} tables)", stitch_ms.len()),
        ],
        vec![
            "subgraph solve, mean per leader (solves)".into(),
            solving
                .iter()
                .map(|s| format!("{} {:.1} ms ({})", s.id, s.mean_ms, s.solves))
                .collect::<Vec<_>>()
                .join(", "),
        ],
        vec!["schedule messages sent (per solve)".into(), {
            let (sent, solves) = solving.iter().fold((0, 0), |(a, b), s| (a + s.schedules, b + s.solves));
            format!("{sent} ({:.1})", sent as f64 / solves.max(1) as f64)
        }],
        vec!["first pose after".into(), first_pose_s.map_or("-".into(), |s| format!("{s:.2} s"))],
        vec!["leader failover".into(), failover_s.map_or("-".into(), |s| format!("{s:.2} s"))],
        vec![
            "take-over after the aggregator stopped".into(),
            stop_failover_s.map_or("-".into(), |s| format!("{s:.2} s")),
        ],
        vec!["agent reported lost after".into(), lost_s.map_or("-".into(), |s| format!("{s:.2} s"))],
        vec![
            "router restarted: tables again / one term after".into(),
            match (router_restarted, router_tables_s, router_one_term_s) {
                (None, ..) => "-".into(),
                (Some(_), t, o) => format!(
                    "{} / {}",
                    t.map_or("none".into(), |t| format!("{t:.2} s")),
                    o.map_or("-".into(), |o| format!("{o:.2} s"))
                ),
            },
        ],
        vec![
            "longest wait for a table while the watch was stopped".into(),
            watch_gap_s.map_or("-".into(), |s| format!("{:.0} ms", s * 1e3)),
        ],
        vec!["messages dropped (bad)".into(), dropped.to_string()],
        vec!["longest wait for a table".into(), format!("{longest_gap_s:.2} s")],
        vec![
            "processes that failed when stopped".into(),
            if failed_at_stop.is_empty() { "none".into() } else { failed_at_stop.join(", ") },
        ],
        vec![
            "processes that exited / stopped unasked".into(),
            format!(
                "{} / {}",
                if exited.is_empty() { "none".into() } else { exited.join(", ") },
                if stopped.is_empty() { "none".into() } else { stopped.join(", ") }
            ),
        ],
    ];
    let mut rows = rows;
    // per leader: what it heard (since its subscriptions last changed) and its CPU time
    for l in &solving {
        let r = l.rounds.max(1) as f64;
        rows.push(vec![
            format!("{}: subgraph nodes (core + halo); per round heard, CPU", l.id),
            format!(
                "{} + {}; {:.1} messages, {:.1} KiB ({} its cores' own), {:.1} ms",
                l.core_nodes,
                l.halo_nodes,
                l.inbound_messages as f64 / r,
                l.inbound_bytes as f64 / r / 1024.0,
                l.inbound_share().map_or("-".into(), |x| format!("{x:.2}×")),
                l.cpu_ms / rounds_run
            ),
        ]);
    }
    rows.push(vec![
        format!(
            "tables per second from {:.0} s{}: mean / fewest in a second",
            a.hostile_from.as_secs_f64(),
            if attacked { " (under attack)" } else { "" }
        ),
        match (tables_per_s_mean, tables_per_s_min) {
            (Some(m), Some(n)) => format!("{m:.1} / {n}"),
            _ => "-".into(),
        },
    ]);
    if attacked {
        rows.push(vec!["hostile messages sent".into(), hostile_sent.to_string()]);
        rows.push(vec!["leader memory growth under attack (largest)".into(), format!("{rss_growth_mib:.1} MiB")]);
        rows.push(vec!["poses not finite".into(), nonfinite_poses.to_string()]);
    }
    print!("{}", crate::table::table(&["", "value"], &rows));
    if a.json {
        let mut j = serde_json::json!({
            "nodes": n,
            "localized": localized,
            "median_error_m": run_median,
            "p90_error_m": run_p90,
            "last_median_error_m": last.median_3d_m,
            "offline_median_error_m": offline.as_ref().map(|o| o.0.median_3d_m),
            "paired_maps": paired.len(),
            "paired_live_median_error_m": paired_live,
            "paired_offline_median_error_m": paired_offline,
            "round_latency_ms": rl,
            "full_round_latency_ms": rl_full,
            "subgraph_solve_ms": solving_ms,
            "subgraph_solves": solving.iter().map(|s| s.solves).sum::<u64>(),
            "schedules_sent": solving.iter().map(|s| s.schedules).sum::<u64>(),
            "e2e_latency_p50_ms": e2e50,
            "e2e_latency_p99_ms": e2e99,
            "tables": tables,
            "first_pose_s": first_pose_s,
            "e2e_steady_p50_ms": steady50,
            "e2e_steady_p99_ms": steady99,
            "failover_s": failover_s,
            "stopped_failover_s": stop_failover_s,
            "agent_lost_s": lost_s,
            "router_tables_again_s": router_tables_s,
            "router_one_term_s": router_one_term_s,
            "watch_stopped_longest_gap_s": watch_gap_s,
            "secure": hub.certs.is_some(),
            "dropped_messages": dropped,
            "longest_table_gap_s": longest_gap_s,
            "exited": exited,
            "failed_at_stop": failed_at_stop,
            "stopped": stopped,
            "hostile_sent": hostile_sent,
            "tables_per_s_min": tables_per_s_min,
            "tables_per_s_mean": tables_per_s_mean,
            "attacked": attacked,
            "leader_rss_growth_mib": rss_growth_mib,
            "nonfinite_poses": nonfinite_poses,
        });
        // the semi-distributed runtime's figures (one object literal of all would exceed the
        // json! macro's recursion limit)
        j["aggregator_stitch_ms_p50"] = serde_json::json!(stitch_p50);
        j["aggregator_stitch_ms_p99"] = serde_json::json!(stitch_p99);
        j["leaders"] = serde_json::json!(a.leaders);
        j["hosts"] = serde_json::json!(sites.as_ref().map_or(1, EmulatedHosts::count));
        j["host_cpus"] = serde_json::json!(sites.as_ref().map(|s| s.cpus));
        j["leader_inbound_share_max"] = serde_json::json!(share_max);
        j["leader_inbound"] = solving
            .iter()
            .map(|s| {
                let r = s.rounds.max(1) as f64;
                serde_json::json!({
                    "id": s.id,
                    "core_nodes": s.core_nodes,
                    "halo_nodes": s.halo_nodes,
                    "rounds": s.rounds,
                    "messages_per_round": s.inbound_messages as f64 / r,
                    "bytes_per_round": s.inbound_bytes as f64 / r,
                    "core_bytes_per_round": s.core_batch_bytes as f64 / r,
                    "share": s.inbound_share(),
                    "cpu_ms_per_round": s.cpu_ms / rounds_run,
                })
            })
            .collect();
        println!("{j}");
    }
    if tables == 0 {
        bail!("no pose table was read in {:.0} s (see the process logs)", a.duration.as_secs_f64());
    }
    if !interrupted {
        if !exited.is_empty() {
            bail!("processes exited while the swarm ran: {} (logs: {})", exited.join(", "), log_dir.display());
        }
        if !failed_at_stop.is_empty() {
            bail!("processes failed when they stopped: {} (logs: {})", failed_at_stop.join(", "), log_dir.display());
        }
        if longest_gap_s > a.max_table_gap.as_secs_f64() {
            bail!(
                "the swarm stopped producing tables for {longest_gap_s:.1} s (more than --max-table-gap; logs: {})",
                log_dir.display()
            );
        }
        if nonfinite_poses > 0 {
            bail!("{nonfinite_poses} published poses were not finite");
        }
    }
    plotted
}

/// What a leader's counters say of its solving.
struct LeaderSolving {
    id: String,
    solves: u64,
    mean_ms: f64,
    /// Schedule messages it sent (a node's peers changed, or a periodic resend).
    schedules: u64,
    /// Each table's stitch while it aggregated (µs).
    stitch_us: Vec<u64>,
    /// What it heard on measurement keys since its subscriptions last changed (see the leader's
    /// counters): messages and bytes over `rounds` rounds, against the bytes of its cores' own
    /// batches, and the nodes of the cores and halos it served; its CPU time over the run.
    inbound_messages: u64,
    inbound_bytes: u64,
    core_batch_bytes: u64,
    rounds: u64,
    core_nodes: u64,
    halo_nodes: u64,
    cpu_ms: f64,
}

impl LeaderSolving {
    /// Its inbound measurement bytes over the swarm's bytes about the core nodes it serves
    /// (1: it hears exactly its part; halos and bundle framing add to it); `None` when it
    /// served no core.
    fn inbound_share(&self) -> Option<f64> {
        (self.core_batch_bytes > 0).then(|| self.inbound_bytes as f64 / self.core_batch_bytes as f64)
    }
}

/// A leader's subgraph solves, their mean time and its schedules, from the counters in the
/// `leader stopped` line of its log; `None` when it did not stop cleanly (killed) or solved
/// nothing.
fn subgraph_solving(log_dir: &std::path::Path, id: &str) -> Option<LeaderSolving> {
    let log = std::fs::read_to_string(log_dir.join(format!("{id}.log"))).ok()?;
    let line = log.lines().rev().find(|l| l.contains("leader stopped"))?;
    let counters = logged_json(line, "counters")?;
    let field = |name: &str| counters.get(name).and_then(serde_json::Value::as_u64);
    let (solves, us, schedules) = (field("subgraph_solves")?, field("solve_us_total")?, field("schedules")?);
    (solves > 0).then(|| LeaderSolving {
        id: id.to_string(),
        solves,
        mean_ms: us as f64 / solves as f64 / 1e3,
        schedules,
        stitch_us: counters
            .get("stitch_us")
            .and_then(serde_json::Value::as_array)
            .map(|v| v.iter().filter_map(serde_json::Value::as_u64).collect())
            .unwrap_or_default(),
        inbound_messages: field("inbound_meas_messages").unwrap_or(0),
        inbound_bytes: field("inbound_meas_bytes").unwrap_or(0),
        core_batch_bytes: field("core_batch_bytes").unwrap_or(0),
        rounds: field("inbound_to_round").unwrap_or(0).saturating_sub(field("inbound_from_round").unwrap_or(0)),
        core_nodes: field("served_core_nodes").unwrap_or(0),
        halo_nodes: field("served_halo_nodes").unwrap_or(0),
        cpu_ms: logged_json(line, "cpu_ms").and_then(|v| v.as_f64()).unwrap_or(f64::NAN),
    })
}

/// Latency "in steady state" counts tables read this long after the first one.
const STEADY_AFTER_S: f64 = 2.0;

fn pct(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    percentile(&s, q)
}

/// Nodes in the table, their errors' summary, and each one's error.
fn summary(
    truth: &[TruthRecord],
    t: Option<&LocalTable>,
) -> (usize, swarmloc::analysis::eval::EvalSummary, Vec<swarmloc::analysis::eval::NodeError>) {
    match t {
        Some(t) => {
            let recs = t.records();
            let (s, errors) = evaluate(truth, &recs);
            (recs.len(), s, errors)
        }
        None => {
            let s = swarmloc::analysis::eval::EvalSummary {
                median_3d_m: f64::NAN,
                p90_3d_m: f64::NAN,
                ..Default::default()
            };
            (0, s, Vec::new())
        }
    }
}
