//! The `swarmloc-leader` and `swarmloc-agent` processes: arguments and main loops (the
//! binaries in `leader/` and `agent/` call these).

use crate::cli::{load_toml, sim_config, ScenarioArgs};
use crate::format::{parse_bytes, Record};
use crate::runtime::agent::{log_nodes, replay_rounds, AgentConfig, AgentCore, Source};
use crate::runtime::leader::{LeaderConfig, LeaderCore};
use crate::runtime::Output;
use crate::sim::World;
use crate::transport::{self, shm, LeaderRun, Recorder, ZenohArgs};
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// The config at `p`, or the defaults.
pub fn config_or_default<T: serde::de::DeserializeOwned + Default>(p: Option<&Path>) -> Result<T> {
    Ok(p.map(load_toml).transpose()?.unwrap_or_default())
}

#[derive(Args, Debug, Clone)]
pub struct LeaderArgs {
    /// Leader TOML (see configs/leader.toml)
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// This candidate's id (leaders are ordered by id: the lowest live one aggregates)
    #[arg(long)]
    pub id: String,
    #[arg(long)]
    pub swarm: Option<String>,
    /// Subgraphs in a plan (0 = one per live leader)
    #[arg(long)]
    pub subgraphs: Option<usize>,
    /// Write every measurement and pose handled as interchange logs in DIR
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Do not publish the pose table into shared memory
    #[arg(long)]
    pub no_shm: bool,
    /// iceoryx2 prefix (isolates runs on one machine)
    #[arg(long)]
    pub shm_prefix: Option<String>,
    /// Stop when stdin closes (set by `swarmloc launch`)
    #[arg(long)]
    pub stop_on_stdin_eof: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

pub fn leader_main(a: LeaderArgs) -> Result<()> {
    let mut cfg: LeaderConfig = config_or_default(a.config.as_deref())?;
    if let Some(s) = &a.swarm {
        cfg.swarm = s.clone();
    }
    if let Some(k) = a.subgraphs {
        cfg.subgraphs = k;
    }
    let core = LeaderCore::new(&a.id, cfg)?;
    let stop = transport::stop_signal(a.stop_on_stdin_eof);
    let shm = if a.no_shm {
        None
    } else {
        let c = shm::config(a.shm_prefix.as_deref())?;
        Some(shm::PoseTablePublisher::new(&c, &core.keys().shm_service())?)
    };
    let record = a.record.as_deref().map(|d| Recorder::create(&d.join(&a.id))).transpose()?;
    let session = transport::open_session(&a.zenoh)?;
    let run = LeaderRun { shm, record, stop, status_every: Duration::from_secs(5) };
    let r = transport::run_leader(core, &session, run);
    transport::close(session);
    r
}

#[derive(Args, Debug, Clone)]
pub struct AgentArgs {
    /// Agent TOML (see configs/agent.toml)
    #[arg(long)]
    pub agent_config: Option<PathBuf>,
    #[arg(long)]
    pub swarm: Option<String>,
    /// The source, by default the simulated radio of a shared scenario (`--preset …`, hosting
    /// the nodes `--host` names); or `--replay FILE`, or `--stdin`
    #[command(flatten)]
    pub scenario: ScenarioArgs,
    /// Node indices of the scenario to host: `3`, `0..32`, `1,4,7`
    #[arg(long, default_value = "0")]
    pub host: String,
    /// Replay an interchange log (ranges grouped into rounds by time)
    #[arg(long)]
    pub replay: Option<PathBuf>,
    /// Read interchange records from a device driver on stdin (JSON Lines)
    #[arg(long)]
    pub stdin: bool,
    /// Node id for the stdin source (default: a uuid generated once and kept in --id-file)
    #[arg(long)]
    pub id: Option<String>,
    #[arg(long)]
    pub id_file: Option<PathBuf>,
    /// Round period (ms)
    #[arg(long)]
    pub period_ms: Option<u64>,
    /// Start of round 0, µs since the Unix epoch (all agents of a run share it)
    #[arg(long)]
    pub epoch_us: Option<u64>,
    /// Print this agent's own poses as pose records (JSON Lines) on stdout
    #[arg(long)]
    pub print_pose: bool,
    #[arg(long)]
    pub stop_on_stdin_eof: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

/// Parses `3`, `0..32` or `1,4,7`.
pub fn parse_hosts(s: &str, n: usize) -> Result<Vec<usize>> {
    let mut out = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        if let Some((a, b)) = part.split_once("..") {
            let (a, b): (usize, usize) =
                (a.parse().context("--host: bad range start")?, b.parse().context("--host: bad range end")?);
            out.extend(a..b);
        } else {
            out.push(part.parse().with_context(|| format!("--host: '{part}' is not a node index"))?);
        }
    }
    if let Some(&bad) = out.iter().find(|&&i| i >= n) {
        bail!("--host: node {bad} does not exist (the scenario has {n} nodes)");
    }
    Ok(out)
}

/// A node id kept in `path` (created with a fresh uuid the first time).
pub fn persistent_id(path: &Path) -> Result<String> {
    if let Ok(s) = std::fs::read_to_string(path) {
        let s = s.trim().to_string();
        crate::runtime::keys::check_chunk("node id", &s).with_context(|| format!("{}", path.display()))?;
        return Ok(s);
    }
    let id = uuid::Uuid::new_v4().to_string();
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("creating {}", d.display()))?;
    }
    std::fs::write(path, format!("{id}\n")).with_context(|| format!("writing {}", path.display()))?;
    Ok(id)
}

fn default_id_file() -> PathBuf {
    let base = std::env::var_os("XDG_STATE_HOME").map(PathBuf::from).unwrap_or_else(|| {
        std::env::var_os("HOME").map(PathBuf::from).unwrap_or_else(|| PathBuf::from(".")).join(".local/state")
    });
    base.join("swarmloc/node-id")
}

pub fn agent_main(a: AgentArgs) -> Result<()> {
    let mut cfg: AgentConfig = config_or_default(a.agent_config.as_deref())?;
    if let Some(s) = &a.swarm {
        cfg.swarm = s.clone();
    }
    if let Some(p) = a.period_ms {
        cfg.round_period_ms = p;
    }
    if let Some(e) = a.epoch_us {
        cfg.epoch_unix_us = e;
    }
    let period_s = cfg.round_period_ms as f64 / 1000.0;
    let mut lines = None;
    let (nodes, source) = if let Some(path) = &a.replay {
        let log = crate::io::read_log(path, false)?;
        let recs: Vec<Record> = log.records;
        let nodes = log_nodes(&recs);
        if nodes.is_empty() {
            bail!("{}: no range records to replay", path.display());
        }
        let (rounds, statics) = replay_rounds(recs, period_s);
        (nodes, Source::Replay { rounds, statics })
    } else if a.stdin {
        let id = match &a.id {
            Some(id) => id.clone(),
            None => persistent_id(a.id_file.as_deref().unwrap_or(&default_id_file()))?,
        };
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || read_stdin_records(tx));
        lines = Some(rx);
        (vec![id], Source::Lines { pending: Vec::new(), statics: Vec::new() })
    } else {
        let world = Arc::new(World::new(&sim_config(&a.scenario)?)?);
        let hosted = parse_hosts(&a.host, world.node_count())?;
        let ids = hosted.iter().map(|&i| world.ids[i].clone()).collect();
        (ids, Source::Sim { world, nodes: hosted })
    };
    let core = AgentCore::new(cfg, nodes, source)?;
    let stop = transport::stop_signal(a.stop_on_stdin_eof && !a.stdin);
    let session = transport::open_session(&a.zenoh)?;
    let print = a.print_pose;
    let r = transport::run_agent(core, &session, stop, lines, |o| match o {
        Output::OwnPose(p) if print => println!("{}", crate::format::to_line(&Record::Pose(p))),
        // the driver's side of the stdin source: what to range from this round on (SPEC
        // readers ignore the unknown type)
        Output::DriverSchedule { node, round, peers } => {
            println!("{}", serde_json::json!({"type": "schedule", "node": node, "round": round, "peers": peers}))
        }
        _ => {}
    });
    transport::close(session);
    r
}

/// Device-driver records from stdin; a bad line is reported (stdin:line:field) and skipped.
fn read_stdin_records(tx: std::sync::mpsc::Sender<Record>) {
    use std::io::BufRead;
    for (k, line) in std::io::stdin().lock().lines().enumerate() {
        let Ok(line) = line else { break };
        let parsed = parse_bytes("stdin", line.as_bytes());
        for e in parsed.errors {
            eprintln!("{}", crate::format::RecordError { line: k + 1, ..e });
        }
        for (_, r) in parsed.records {
            if tx.send(r).is_err() {
                return;
            }
        }
    }
}
