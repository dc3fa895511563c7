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
    /// Start of the agents' round 0 (µs since the Unix epoch; default: the config's, else
    /// taken from the first batch)
    #[arg(long)]
    pub epoch_us: Option<u64>,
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

/// Writes what a process handled as interchange logs (SPEC): `meas.jsonl`, `poses.jsonl`, in a
/// directory of their own: an earlier recording is never overwritten (a second run records
/// into `<dir>-2`, and so on). Written data is synced with every [`Recorder::flush`]; a write
/// that fails is reported once and counted, and recording stops while the process goes on.
pub struct Recorder {
    pub dir: PathBuf,
    meas: std::io::BufWriter<std::fs::File>,
    poses: std::io::BufWriter<std::fs::File>,
    /// Writes that failed (the first is logged with its error).
    pub errors: u64,
}

impl Recorder {
    /// Records into `dir`, or the first of `dir-2`, `dir-3`, … that holds no recording.
    pub fn create(dir: &Path) -> Result<Self> {
        let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let free = (1..1000)
            .map(|k| if k == 1 { dir.to_path_buf() } else { dir.with_file_name(format!("{name}-{k}")) })
            .find(|d| !d.join("meas.jsonl").exists() && !d.join("poses.jsonl").exists())
            .with_context(|| format!("no free recording directory beside {}", dir.display()))?;
        std::fs::create_dir_all(&free).with_context(|| format!("creating {}", free.display()))?;
        let open = |n: &str| -> Result<std::io::BufWriter<std::fs::File>> {
            let p = free.join(n);
            let f = std::fs::OpenOptions::new()
                .write(true)
                .create_new(true)
                .open(&p)
                .with_context(|| format!("creating {}", p.display()))?;
            Ok(std::io::BufWriter::new(f))
        };
        let (meas, poses) = (open("meas.jsonl")?, open("poses.jsonl")?);
        tracing::info!(dir = %free.display(), "recording");
        Ok(Self { dir: free, meas, poses, errors: 0 })
    }

    fn write(&mut self, poses: bool, recs: impl IntoIterator<Item = Record>) {
        if self.errors > 0 {
            return;
        }
        let w = if poses { &mut self.poses } else { &mut self.meas };
        for r in recs {
            if let Err(e) = writeln!(w, "{}", to_line(&r)) {
                self.failed(&e);
                return;
            }
        }
    }

    fn failed(&mut self, e: &std::io::Error) {
        if self.errors == 0 {
            tracing::error!(dir = %self.dir.display(), error = %e, "recording failed: stopped (the leader goes on)");
        }
        self.errors += 1;
    }

    /// Flushes and syncs both logs to disk.
    pub fn flush(&mut self) {
        if self.errors > 0 {
            return;
        }
        for w in [&mut self.meas, &mut self.poses] {
            if let Err(e) = w.flush().and_then(|_| w.get_ref().sync_data()) {
                if self.errors == 0 {
                    tracing::error!(dir = %self.dir.display(), error = %e, "recording failed: stopped (the leader goes on)");
                }
                self.errors += 1;
                return;
            }
        }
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
                    r.write(true, t.poses.iter().map(|p| Record::Pose(p.record(t.t))));
                }
            }
            Output::Handled(b) => {
                if let Some(r) = self.record.as_mut() {
                    r.write(false, b.records());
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
    if let Some(e) = a.epoch_us {
        cfg.epoch_unix_us = e;
    }
    let mut core = LeaderCore::new(&a.id, cfg)?;
    let stop = stop_signal(a.stop_on_stdin_eof);
    // without the local table a leader still serves its subgraphs and the zenoh streams
    let shm = if a.no_shm {
        None
    } else {
        match PoseTablePublisher::new(a.shm_prefix.as_deref(), &core.keys().shm_service()) {
            Ok(p) => Some(p),
            Err(e) => {
                tracing::error!(error = %e, "no shared-memory pose table from this leader: local readers get none while it aggregates");
                None
            }
        }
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
                refused = core.stats.refused_total(),
                queue_drops = leader.queue_drops(),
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
    let queue_drops = leader.queue_drops();
    let core = leader.core();
    let counters = serde_json::to_string(&core.counters).unwrap_or_default();
    let wire = serde_json::to_string(&core.stats).unwrap_or_default();
    let record_errors = outputs.record.as_ref().map_or(0, |r| r.errors);
    let cpu_ms = swarmloc::transport::process::cpu_time_ms().unwrap_or(f64::NAN);
    tracing::info!(id = %core.id, %counters, %wire, queue_drops, record_errors, cpu_ms, "leader stopped");
    if record_errors > 0 {
        anyhow::bail!("{record_errors} recording writes failed (see the log)");
    }
    Ok(())
}
