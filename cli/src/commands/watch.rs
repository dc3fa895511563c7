//! `swarmloc watch`: the live pose stream as a table (or pose records), from zenoh or from
//! shared memory on this machine.

use crate::args::parse_duration;
use anyhow::{bail, Result};
use clap::Args;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use swarmloc::model::format::{PoseRecord, Record};
use swarmloc::protocol::keys::Keys;
use swarmloc::protocol::wire::{Message, WireStats};
use swarmloc::transport::process::stop_signal;
use swarmloc::transport::shm::PoseTableReader;
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};
use swarmloc::transport::{Event, Transport};

#[derive(Args, Debug)]
pub struct WatchArgs {
    #[arg(long, default_value = "default")]
    pub swarm: String,
    /// Only this node
    #[arg(long)]
    pub node: Option<String>,
    /// Pose records as JSON Lines instead of a table
    #[arg(long)]
    pub json: bool,
    /// Read the pose table from shared memory on this machine (iceoryx2), not zenoh
    #[arg(long)]
    pub local: bool,
    #[arg(long)]
    pub shm_prefix: Option<String>,
    /// Stop after this many tables
    #[arg(long)]
    pub count: Option<usize>,
    /// Give up when no table arrives for this long
    #[arg(long, default_value = "30s", value_parser = parse_duration)]
    pub timeout: Duration,
    /// Stop when stdin closes (set by `swarmloc launch`)
    #[arg(long)]
    pub stop_on_stdin_eof: bool,
    #[command(flatten)]
    pub zenoh: ZenohArgs,
}

fn show(a: &WatchArgs, round: u64, recs: &[PoseRecord], extra: &str) {
    let recs: Vec<&PoseRecord> = recs.iter().filter(|p| a.node.as_ref().is_none_or(|n| &p.id == n)).collect();
    if a.json {
        for p in recs {
            println!("{}", swarmloc::model::format::to_line(&Record::Pose(p.clone())));
        }
        return;
    }
    let rows: Vec<Vec<String>> = recs
        .iter()
        .map(|p| {
            vec![
                p.id.clone(),
                format!("{:.2}", p.x),
                format!("{:.2}", p.y),
                format!("{:.2}", p.z),
                p.yaw_rad.map_or("-".into(), |y| format!("{:.1}", y.to_degrees())),
                p.std_m.map_or("-".into(), |s| format!("{s:.2}")),
                p.subgraph.clone(),
            ]
        })
        .collect();
    if std::io::IsTerminal::is_terminal(&std::io::stdout()) {
        print!("\x1b[2J\x1b[H");
    }
    println!("round {round}{extra}");
    print!("{}", crate::table::table(&["node", "x m", "y m", "z m", "yaw °", "σ m", "subgraph"], &rows));
}

pub fn run(a: WatchArgs) -> Result<()> {
    let keys = Keys::new(&a.swarm)?;
    let stop = stop_signal(a.stop_on_stdin_eof);
    let mut shown = 0usize;
    let mut last = Instant::now();
    if a.local {
        let reader = PoseTableReader::new(a.shm_prefix.as_deref(), &keys.shm_service())?;
        let mut round = None;
        while !stop.load(Ordering::Relaxed) && a.count.is_none_or(|c| shown < c) {
            if let Some(t) = reader.latest()? {
                if round != Some((t.header.round, t.header.epoch)) {
                    round = Some((t.header.round, t.header.epoch));
                    let e2e = t.read_unix_us.saturating_sub(t.header.oldest_sent_unix_us) as f64 / 1000.0;
                    show(&a, t.header.round, &t.records(), &format!(" (shared memory, {e2e:.1} ms after measuring)"));
                    shown += 1;
                    last = Instant::now();
                }
            }
            if last.elapsed() > a.timeout {
                bail!(
                    "no pose table in shared memory for {:.0} s (is a leader running on this machine?)",
                    a.timeout.as_secs_f64()
                );
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        return Ok(());
    }
    let mut transport = ZenohTransport::open(&a.zenoh)?;
    let key = a.node.as_ref().map_or(keys.poses(), |n| keys.pose(n));
    transport.subscribe(&key)?;
    let mut stats = WireStats::default();
    while !stop.load(Ordering::Relaxed) && a.count.is_none_or(|c| shown < c) {
        for e in transport.recv(Duration::from_millis(100)) {
            let Event::Message { key, message } = e else { continue };
            if let Some(Message::Poses(t)) = stats.count(&key, message) {
                let recs: Vec<PoseRecord> = t.poses.iter().map(|p| p.record(t.t)).collect();
                let lost = if t.lost.is_empty() { String::new() } else { format!(", lost: {}", t.lost.join(" ")) };
                show(&a, t.round, &recs, &format!(" (aggregator {}{lost})", t.term.leader));
                shown += 1;
                last = Instant::now();
            }
        }
        if last.elapsed() > a.timeout {
            bail!("no pose table on {key} for {:.0} s", a.timeout.as_secs_f64());
        }
    }
    if stats.dropped() > 0 {
        eprintln!("watch: dropped {} undecodable messages", stats.dropped());
    }
    Ok(())
}
