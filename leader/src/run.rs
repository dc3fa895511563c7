//! The `swarmloc-leader` process: its arguments, and its loop over zenoh with the pose table in
//! shared memory and, on request, a record of what it handled.

use crate::process::{Jobs, LeaderProcess};
use crate::{LeaderConfig, LeaderCore, Output};
use anyhow::{Context, Result};
use clap::Args;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use swarmloc::io::config_or_default;
use swarmloc::model::format::{to_line, Record};
use swarmloc::transport::now_us;
use swarmloc::transport::process::stop_signal;
use swarmloc::transport::shm::PoseTablePublisher;
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};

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

/// Writes what a process handled as interchange logs (SPEC): `meas.jsonl`, `poses.jsonl`.
pub struct Recorder {
    meas: std::io::BufWriter<std::fs::File>,
    poses: std::io::BufWriter<std::fs::File>,
}

impl Recorder {
    pub fn create(dir: &Path) -> Result<Self> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        let open = |n: &str| -> Result<std::io::BufWriter<std::fs::File>> {
            let p = dir.join(n);
            Ok(std::io::BufWriter::new(std::fs::File::create(&p).with_context(|| format!("creating {}", p.display()))?))
        };
        Ok(Self { meas: open("meas.jsonl")?, poses: open("poses.jsonl")? })
    }

    fn write(w: &mut impl Write, recs: impl IntoIterator<Item = Record>) {
        for r in recs {
            let _ = writeln!(w, "{}", to_line(&r));
        }
    }

    pub fn flush(&mut self) {
        let _ = self.meas.flush();
        let _ = self.poses.flush();
    }
}

/// Where a leader's tables and handled batches go.
struct Outputs {
    shm: Option<PoseTablePublisher>,
    record: Option<Recorder>,
}

impl Outputs {
    fn take(&mut self, o: Output) {
        match o {
            Output::Table(t) => {
                if let Some(s) = self.shm.as_mut() {
                    if let Err(e) = s.publish(&t) {
                        tracing::warn!(error = %e, "shared-memory publish failed");
                    }
                }
                if let Some(r) = self.record.as_mut() {
                    Recorder::write(&mut r.poses, t.poses.iter().map(|p| Record::Pose(p.record(t.t))));
                }
            }
            Output::Handled(b) => {
                if let Some(r) = self.record.as_mut() {
                    Recorder::write(&mut r.meas, b.records());
                }
            }
            Output::Publish { .. } | Output::Job(_) => {}
        }
    }
}

/// Runs a leader candidate until it is told to stop (Ctrl-C, SIGTERM, or stdin closing with
/// `--stop-on-stdin-eof`). Its last log line, `leader stopped`, carries its counters and wire
/// statistics as JSON (`counters={…} wire={…}`), which `swarmloc launch` reads.
pub fn run(a: LeaderArgs) -> Result<()> {
    let mut cfg: LeaderConfig = config_or_default(a.config.as_deref())?;
    if let Some(s) = &a.swarm {
        cfg.swarm = s.clone();
    }
    if let Some(k) = a.subgraphs {
        cfg.subgraphs = k;
    }
    let mut core = LeaderCore::new(&a.id, cfg)?;
    let stop = stop_signal(a.stop_on_stdin_eof);
    let shm = if a.no_shm {
        None
    } else {
        Some(PoseTablePublisher::new(a.shm_prefix.as_deref(), &core.keys().shm_service())?)
    };
    let record = a.record.as_deref().map(|d| Recorder::create(&d.join(&a.id))).transpose()?;
    core.emit_handled = record.is_some();
    let mut outputs = Outputs { shm, record };
    let keys = core.keys().clone();
    let transport = ZenohTransport::open(&a.zenoh)?;
    let mut leader = LeaderProcess::start(core, transport, Jobs::Threads)?;
    tracing::info!(id = %a.id, swarm = %keys, "leader up");
    let status_every = Duration::from_secs(5);
    let mut last_status = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        leader.step(&now_us, Duration::from_millis(1), &mut |o| outputs.take(o));
        if last_status.elapsed() >= status_every {
            last_status = Instant::now();
            let core = leader.core();
            let c = &core.counters;
            tracing::info!(
                id = %core.id,
                aggregator = core.is_aggregator(),
                batches = c.batches,
                solves = c.subgraph_solves,
                tables = c.tables,
                dropped = core.stats.dropped(),
                "status"
            );
            if let Some(r) = outputs.record.as_mut() {
                r.flush();
            }
        }
    }
    if let Some(r) = outputs.record.as_mut() {
        r.flush();
    }
    let core = leader.core();
    let counters = serde_json::to_string(&core.counters).unwrap_or_default();
    let wire = serde_json::to_string(&core.stats).unwrap_or_default();
    tracing::info!(id = %core.id, %counters, %wire, "leader stopped");
    Ok(())
}
