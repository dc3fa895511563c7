//! The `swarmloc-agent` process: its arguments, its measurement source, and its loop over zenoh.

use crate::process::AgentProcess;
use crate::{log_nodes, replay_rounds, AgentConfig, AgentCore, Output, Source};
use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;
use swarmloc::io::{config_or_default, read_log, scenario_config};
use swarmloc::model::format::{parse_bytes, to_line, Record, RecordError};
use swarmloc::protocol::keys::check_chunk;
use swarmloc::sim::{ScenarioArgs, World};
use swarmloc::transport::now_us;
use swarmloc::transport::process::stop_signal;
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};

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
        check_chunk("node id", &s).with_context(|| format!("{}", path.display()))?;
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

/// Runs an agent until it is told to stop (Ctrl-C, SIGTERM, or stdin closing with
/// `--stop-on-stdin-eof`; the stdin source stops when its driver closes stdin).
pub fn run(a: AgentArgs) -> Result<()> {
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
        let log = read_log(path, false)?;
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
        let world = Arc::new(World::new(&scenario_config(&a.scenario)?)?);
        let hosted = parse_hosts(&a.host, world.node_count())?;
        let ids = hosted.iter().map(|&i| world.ids[i].clone()).collect();
        (ids, Source::Sim { world, nodes: hosted })
    };
    let core = AgentCore::new(cfg, nodes, source)?;
    let stop = stop_signal(a.stop_on_stdin_eof && !a.stdin);
    let transport = ZenohTransport::open(&a.zenoh)?;
    let mut agent = AgentProcess::start(core, transport)?;
    let print = a.print_pose;
    let mut sink = |o: Output| match o {
        Output::OwnPose(p) if print => println!("{}", to_line(&Record::Pose(p))),
        // the driver's side of the stdin source: what to range from this round on (SPEC
        // readers ignore the unknown type)
        Output::DriverSchedule { node, round, peers } => {
            println!("{}", serde_json::json!({"type": "schedule", "node": node, "round": round, "peers": peers}))
        }
        _ => {}
    };
    while !stop.load(Ordering::Relaxed) {
        if let Some(l) = &lines {
            for r in l.try_iter() {
                agent.push_record(r);
            }
        }
        // sleep until the next round starts (or a message comes); a device driver's lines
        // are picked up at least every 10 ms
        let wait = agent.until_next_round(now_us()).clamp(200, if lines.is_some() { 10_000 } else { 50_000 });
        agent.receive(Duration::from_micros(wait), &mut sink);
        agent.tick(now_us(), &mut sink);
    }
    Ok(())
}

/// Device-driver records from stdin; a bad line is reported (stdin:line:field) and skipped.
fn read_stdin_records(tx: std::sync::mpsc::Sender<Record>) {
    use std::io::BufRead;
    for (k, line) in std::io::stdin().lock().lines().enumerate() {
        let Ok(line) = line else { break };
        let parsed = parse_bytes("stdin", line.as_bytes());
        for e in parsed.errors {
            eprintln!("{}", RecordError { line: k + 1, ..e });
        }
        for (_, r) in parsed.records {
            if tx.send(r).is_err() {
                return;
            }
        }
    }
}
