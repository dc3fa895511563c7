//! The distributed runtime over real zenoh on loopback, with real processes (multicast
//! scouting off, ports chosen by the OS, every process stopped and every await bounded).

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

fn bin() -> Command {
    Command::new(env!("CARGO_BIN_EXE_swarmloc"))
}

/// A child process, killed on drop; its stdout and stderr lines arrive on channels.
struct Proc {
    child: Child,
    out: mpsc::Receiver<String>,
    err: mpsc::Receiver<String>,
}

impl Proc {
    fn start(cmd: &mut Command) -> Proc {
        let mut child = cmd.stdin(Stdio::piped()).stdout(Stdio::piped()).stderr(Stdio::piped()).spawn().expect("spawn");
        let lines = |r: Box<dyn std::io::Read + Send>| {
            let (tx, rx) = mpsc::channel();
            std::thread::spawn(move || {
                for l in BufReader::new(r).lines().map_while(Result::ok) {
                    if tx.send(l).is_err() {
                        break;
                    }
                }
            });
            rx
        };
        let out = lines(Box::new(child.stdout.take().unwrap()));
        let err = lines(Box::new(child.stderr.take().unwrap()));
        Proc { child, out, err }
    }

    /// The first stdout line that satisfies `f`, within `timeout`.
    fn wait_line(&self, timeout: Duration, f: impl Fn(&str) -> bool) -> Option<String> {
        let end = Instant::now() + timeout;
        while let Some(left) = end.checked_duration_since(Instant::now()) {
            match self.out.recv_timeout(left) {
                Ok(l) if f(&l) => return Some(l),
                Ok(_) => {}
                Err(_) => return None,
            }
        }
        None
    }

    /// Closes stdin (the process stops) and waits, bounded; returns stderr.
    fn stop(mut self) -> String {
        drop(self.child.stdin.take());
        let end = Instant::now() + Duration::from_secs(10);
        while Instant::now() < end {
            if let Ok(Some(_)) = self.child.try_wait() {
                break;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
        self.err.try_iter().collect::<Vec<_>>().join("\n")
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn last_json(stdout: &str) -> serde_json::Value {
    let line = stdout.lines().rev().find(|l| l.starts_with('{')).expect("a JSON summary line");
    serde_json::from_str(line).unwrap()
}

/// Building preset as 32 agent processes and 2 leaders: poses arrive over iceoryx2 and are
/// accurate; the aggregator is killed mid-run and poses resume; one agent is killed and its
/// node is reported lost; the recorded log replays offline.
#[test]
fn launch_localizes_and_survives_a_leader_and_an_agent() {
    let rec = std::env::temp_dir().join(format!("swarmloc-test-{}-record", std::process::id()));
    let _ = std::fs::remove_dir_all(&rec);
    let _shm = SHM.lock().unwrap_or_else(|e| e.into_inner());
    let shm_before = shm_files();
    let out = bin()
        .args(["launch", "--preset", "building", "--leaders", "2", "--duration", "14s", "--json"])
        .args(["--kill-leader-at", "6s", "--kill-agent-at", "9s", "--record"])
        .arg(&rec)
        .output()
        .expect("run launch");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "launch failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&stdout);
    assert_eq!(j["nodes"], 32);
    assert!(j["localized"].as_u64().unwrap() >= 31, "{j}");
    let median = j["median_error_m"].as_f64().unwrap();
    assert!(median < 2.0, "median error {median} m: {j}");
    // the sampled maps against offline solves of the windows they were solved from (the 5 %
    // target is a benchmark figure; here a loose bound through a failover, in a debug build)
    let (live, offline) =
        (j["paired_live_median_error_m"].as_f64().unwrap(), j["paired_offline_median_error_m"].as_f64().unwrap());
    assert!(j["paired_maps"].as_u64().unwrap() >= 5, "{j}");
    assert!(live <= 1.25 * offline, "live {live} m against offline {offline} m on the same measurements: {j}");
    let failover = j["failover_s"].as_f64().expect("poses resumed after the aggregator was killed");
    assert!(failover < 10.0, "{j}");
    assert!(j["agent_lost_s"].as_f64().is_some(), "the killed agent's node is reported lost: {j}");
    assert!(j["e2e_latency_p50_ms"].as_f64().unwrap() > 0.0);
    // the surviving leaders logged their subgraph solves when they stopped
    assert!(j["subgraph_solves"].as_u64().unwrap() > 0 && j["subgraph_solve_ms"].as_f64().unwrap() > 0.0, "{j}");
    // the surviving leader recorded what it handled; it solves offline
    let meas = rec.join("leader-1").join("meas.jsonl");
    let poses = rec.join("leader-1").join("poses.jsonl");
    assert!(std::fs::metadata(&meas).map(|m| m.len() > 0).unwrap_or(false), "no recording at {}", meas.display());
    assert!(std::fs::metadata(&poses).map(|m| m.len() > 0).unwrap_or(false));
    let solved = rec.join("offline.jsonl");
    let s = bin().arg("solve").arg("--input").arg(&meas).arg("--output").arg(&solved).output().unwrap();
    assert!(s.status.success(), "{}", String::from_utf8_lossy(&s.stderr));
    let _ = std::fs::remove_dir_all(&rec);
    // nothing of iceoryx2's is left behind, though a leader was killed mid-run (the survivors
    // clean up its dead node); the one global management segment of the default prefix is
    // created by the first run on a machine and kept by iceoryx2 by design
    let left = shm_files_since(&shm_before);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
}

/// A swarm over two emulated hosts (network namespaces, one router each, linked; a CPU quota
/// each): leaders and agents on both, tables from leaders of both hosts stitched, and nothing
/// left behind — namespaces, bridge, cgroups. Needs root (CI runs as root).
#[test]
fn a_swarm_over_two_emulated_hosts_localizes_and_leaves_nothing_behind() {
    if let Some(why) = swarmloc_cli::hosts::unsupported() {
        eprintln!("skipped: {why}");
        return;
    }
    let _shm = SHM.lock().unwrap_or_else(|e| e.into_inner());
    let child = bin()
        .args(["launch", "--preset", "building", "--leaders", "3", "--hosts", "2", "--duration", "10s", "--json"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("run launch");
    let pid = child.id();
    let out = child.wait_with_output().expect("launch ran");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "launch failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&stdout);
    assert_eq!((j["hosts"].as_u64(), j["leaders"].as_u64()), (Some(2), Some(3)), "{j}");
    assert!(j["host_cpus"].as_f64().is_some_and(|c| c > 0.0), "{j}");
    assert!(j["localized"].as_u64().unwrap() >= 31, "{j}");
    assert!(j["median_error_m"].as_f64().unwrap() < 2.0, "{j}");
    // every leader served a part, on whichever host it ran
    let inbound = j["leader_inbound"].as_array().expect("per-leader inbound");
    assert_eq!(inbound.len(), 3, "{j}");
    assert!(inbound.iter().all(|l| l["core_nodes"].as_u64().unwrap_or(0) > 0), "{j}");
    let netns = std::process::Command::new("ip").args(["netns", "list"]).output().unwrap();
    let left = String::from_utf8_lossy(&netns.stdout);
    assert!(!left.contains(&format!("swarmloc-{pid}-")), "namespaces left behind: {left}");
    let links = std::process::Command::new("ip").args(["-br", "link"]).output().unwrap();
    assert!(!String::from_utf8_lossy(&links.stdout).contains(&format!("slb{pid} ")), "the bridge was left behind");
    for base in ["/sys/fs/cgroup", "/sys/fs/cgroup/cpu"] {
        assert!(!std::path::Path::new(&format!("{base}/swarmloc-{pid}-h0")).exists(), "a cgroup left in {base}");
    }
}

/// The router killed and started again 3 s later, and a `watch` reader stopped for 4 s, in one
/// authenticated room swarm: tables come again over zenoh after the router is back, they come
/// from one term by the end, and the run goes on (no process exited, no wait for a table over
/// launch's --max-table-gap).
#[test]
fn a_swarm_survives_its_router_restarting_and_a_stopped_reader() {
    let _shm = SHM.lock().unwrap_or_else(|e| e.into_inner());
    let out = bin()
        .args(["launch", "--preset", "room", "--leaders", "2", "--duration", "16s", "--json"])
        .args(["--restart-router-at", "4s", "--router-down-for", "3s", "--stop-watch-at", "9s", "--stop-for", "4s"])
        .output()
        .expect("run launch");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "launch failed:\n{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&stdout);
    assert_eq!(j["secure"], true, "{j}");
    assert_eq!(j["localized"], 6, "{j}");
    assert!(j["router_tables_again_s"].as_f64().is_some(), "no table over zenoh after the router came back: {j}");
    assert!(j["router_one_term_s"].as_f64().is_some(), "{j}");
    assert!(j["watch_stopped_longest_gap_s"].as_f64().is_some(), "the watch drill did not run: {j}");
    assert!(j["exited"].as_array().is_some_and(|e| e.is_empty()), "{j}");
}

/// Ctrl-C stops `launch` cleanly: it prints its summary and exits 0, and leaves no process of
/// its swarm and nothing of iceoryx2's behind.
#[test]
fn ctrl_c_stops_launch_and_everything_it_started() {
    let _shm = SHM.lock().unwrap_or_else(|e| e.into_inner());
    let shm_before = shm_files();
    let mut p =
        Proc::start(bin().args(["launch", "--preset", "room", "--leaders", "2", "--duration", "300s", "--json"]));
    let pid = p.child.id();
    let swarm = format!("launch-{pid}");
    // the live summary (stderr) shows every node localized
    let end = Instant::now() + Duration::from_secs(90);
    let mut live = false;
    while let Some(left) = end.checked_duration_since(Instant::now()) {
        match p.err.recv_timeout(left) {
            Ok(l) if l.contains("localized") && l.split_whitespace().any(|w| w == "6/6") => {
                live = true;
                break;
            }
            Ok(_) => {}
            Err(_) => break,
        }
    }
    assert!(live, "launch never showed the six nodes localized");
    assert!(!swarm_processes(&swarm).is_empty(), "the swarm's processes are not visible in /proc");
    let sent = Command::new("kill").args(["-INT", &pid.to_string()]).status().expect("run kill");
    assert!(sent.success());
    let end = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = p.child.try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < end, "launch did not stop within 60 s of Ctrl-C");
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "launch exited with {status} after Ctrl-C");
    let stdout: Vec<String> = p.out.try_iter().collect();
    let j = last_json(&stdout.join("\n"));
    assert_eq!(j["localized"], 6, "{j}");
    let left = swarm_processes(&swarm);
    assert!(left.is_empty(), "processes of {swarm} still running after launch exited: {left:?}");
    let left = shm_files_since(&shm_before);
    assert!(left.is_empty(), "shared-memory files left behind: {left:?}");
    // an interrupted launch keeps its processes' logs for the user; the test removes them
    let logs = std::env::temp_dir().join(format!("swarmloc-{swarm}"));
    assert!(logs.join("leader-0.log").exists(), "the interrupted launch kept its logs in {}", logs.display());
    let _ = std::fs::remove_dir_all(&logs);
}

/// The tests that start iceoryx2 services take turns, so each sees only its own files.
static SHM: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Command lines of the running processes that name `swarm`.
fn swarm_processes(swarm: &str) -> Vec<String> {
    std::fs::read_dir("/proc")
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| std::fs::read(e.path().join("cmdline")).ok())
        .map(|c| String::from_utf8_lossy(&c).replace('\0', " "))
        .filter(|c| c.contains(swarm))
        .collect()
}

/// iceoryx2's files that were not there `before`, but for the default prefix's one global
/// management segment, which the first run on a machine creates and iceoryx2 keeps.
fn shm_files_since(before: &std::collections::BTreeSet<String>) -> Vec<String> {
    shm_files().difference(before).filter(|f| !f.ends_with(".global_mgmt")).cloned().collect()
}

/// Every file and directory iceoryx2 keeps: segments in /dev/shm, node and service records
/// under /tmp/iceoryx2.
fn shm_files() -> std::collections::BTreeSet<String> {
    fn walk(dir: &std::path::Path, out: &mut std::collections::BTreeSet<String>) {
        for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
            let p = e.path();
            out.insert(p.display().to_string());
            if p.is_dir() {
                walk(&p, out);
            }
        }
    }
    let mut out = std::collections::BTreeSet::new();
    walk(std::path::Path::new("/dev/shm"), &mut out);
    walk(std::path::Path::new("/tmp/iceoryx2"), &mut out);
    out
}

/// Runs `swarmloc certs ARGS` and checks it succeeded.
fn certs(args: &[&str]) {
    let out = bin().arg("certs").args(args).output().expect("run certs");
    assert!(out.status.success(), "certs {args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

/// An authenticated swarm through `swarmloc router` (mutual TLS, access control): identities
/// from `swarmloc certs`, a leader and an agent process hosting the room preset's six nodes,
/// `watch` prints their poses, a device driver on stdin. A client without a certificate, or with
/// one of another authority, is refused; an agent's certificate cannot publish for another node,
/// a plan or poses, nor declare a leader's or another node's token, where its own node's key gets
/// through (its garbage is dropped and counted by the leader).
#[test]
fn an_authenticated_swarm_through_the_router_refuses_what_identities_do_not_allow() {
    let dir = std::env::temp_dir().join(format!("swarmloc-auth-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let d = dir.to_str().unwrap();
    let swarm = format!("t{}", std::process::id());
    certs(&["init", "--dir", d, "--swarm", &swarm]);
    certs(&["issue", "--dir", d, "--role", "router", "--id", "hub", "--endpoint", "quic/127.0.0.1:0"]);
    certs(&["issue", "--dir", d, "--role", "leader", "--id", "leader-a"]);
    certs(&["issue", "--dir", d, "--role", "agent", "--id", "room", "--nodes", "n0,n1,n2,n3,n4,n5"]);
    certs(&["issue", "--dir", d, "--role", "agent", "--id", "dev", "--nodes", "dev-1"]);
    certs(&["issue", "--dir", d, "--role", "reader", "--id", "watch"]);
    let config = |stem: &str| dir.join(format!("{stem}.json5")).display().to_string();

    let router = Proc::start(bin().args(["router", "--zenoh-config", &config("router-hub")]));
    let line = router.wait_line(Duration::from_secs(20), |l| l.contains("listening on")).expect("router up");
    let ep = line.rsplit("listening on ").next().unwrap().split(',').next().unwrap().trim().to_string();
    assert!(ep.starts_with("quic/127.0.0.1:"), "{line}");
    let client = |c: &mut Command, stem: &str| {
        c.args(["--swarm", &swarm, "--zenoh-config", &config(stem), "--connect", &ep, "--stop-on-stdin-eof"]);
    };
    let mut l = bin();
    l.args(["leader", "--id", "leader-a", "--no-shm"]).env("RUST_LOG", "info");
    client(&mut l, "leader-leader-a");
    let leader = Proc::start(&mut l);
    let mut a = bin();
    a.args(["agent", "--preset", "room", "--host", "0..6"]);
    client(&mut a, "agent-room");
    let agent = Proc::start(&mut a);
    let mut w = bin();
    w.args(["watch", "--json", "--count", "1", "--timeout", "30s"]);
    client(&mut w, "reader-watch");
    let watch = Proc::start(&mut w);
    let pose = watch.wait_line(Duration::from_secs(40), |l| l.contains("\"type\":\"pose\"")).expect("a pose arrives");
    let v: serde_json::Value = serde_json::from_str(&pose).unwrap();
    assert!(v["x"].as_f64().unwrap().is_finite());

    // a device driver on stdin: a bad line is reported with its line number and skipped
    let mut g = bin();
    g.args(["agent", "--stdin", "--id", "dev-1"]);
    client(&mut g, "agent-dev");
    let mut device = Proc::start(&mut g);
    {
        use std::io::Write;
        let stdin = device.child.stdin.as_mut().unwrap();
        writeln!(stdin, "{{\"type\":\"range\",\"t\":0,\"from\":\"dev-1\"}}").unwrap();
        writeln!(stdin, "{{\"type\":\"range\",\"t\":0,\"from\":\"dev-1\",\"to\":\"n01\",\"range_m\":2.0}}").unwrap();
    }
    let err = device.err.recv_timeout(Duration::from_secs(20)).expect("the bad line is reported");
    assert!(err.contains("stdin:1"), "{err}");
    // and it is told what to range: every peer, until its leader has selected
    let told =
        device.wait_line(Duration::from_secs(20), |l| l.contains("\"type\":\"schedule\"")).expect("a schedule line");
    let v: serde_json::Value = serde_json::from_str(&told).unwrap();
    assert_eq!((v["node"].as_str(), v["peers"].is_null()), (Some("dev-1"), true), "{told}");

    use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};
    use swarmloc::transport::{Event, Transport};
    // no certificate: refused (the session does not open), and refused to start at all
    // without --insecure
    let plain = ZenohArgs { mode: Some("client".into()), connect: vec![ep.clone()], ..Default::default() };
    let refused = ZenohTransport::open(&plain).err().expect("an unauthenticated client is refused to start");
    assert!(refused.to_string().contains("without authentication"), "{refused}");
    assert!(
        ZenohTransport::open(&ZenohArgs { insecure: true, ..plain.clone() }).is_err(),
        "a client without a certificate"
    );
    // a certificate of another authority: refused by the router
    let other = dir.join("other");
    let o = other.to_str().unwrap();
    certs(&["init", "--dir", o, "--swarm", &swarm]);
    certs(&["issue", "--dir", o, "--role", "leader", "--id", "leader-a"]);
    let forged = ZenohArgs {
        zenoh_config: Some(other.join("leader-leader-a.json5")),
        connect: vec![ep.clone()],
        ..Default::default()
    };
    assert!(ZenohTransport::open(&forged).is_err(), "a certificate of another authority");

    // what an agent's certificate may not do, seen by a reader of the whole swarm
    let session = |stem: &str| {
        let z = ZenohArgs {
            zenoh_config: Some(dir.join(format!("{stem}.json5"))),
            connect: vec![ep.clone()],
            ..Default::default()
        };
        ZenohTransport::open(&z).unwrap_or_else(|e| panic!("{stem}: {e}"))
    };
    let mut reader = session("reader-watch");
    reader.subscribe(&format!("swarmloc/{swarm}/**")).unwrap();
    reader.watch_tokens(&format!("swarmloc/{swarm}/alive/**")).unwrap();
    let mut dev = session("agent-dev");
    std::thread::sleep(Duration::from_millis(500));
    let denied = [
        format!("swarmloc/{swarm}/meas/n1"),
        format!("swarmloc/{swarm}/meas/host-n0"),
        format!("swarmloc/{swarm}/plan"),
        format!("swarmloc/{swarm}/poses"),
        format!("swarmloc/{swarm}/pose/n1"),
        format!("swarmloc/{swarm}/schedule/n1"),
    ];
    let denied_tokens = [format!("swarmloc/{swarm}/alive/leader/aaa"), format!("swarmloc/{swarm}/alive/agent/dev-2")];
    for key in &denied_tokens {
        dev.declare_token(key).unwrap();
    }
    // every 100 ms the forged messages, and garbage on its own node's key, which gets through
    // (a new publisher's first samples can go before it has heard of any subscriber)
    let own = format!("swarmloc/{swarm}/meas/dev-1");
    let mut seen: Vec<String> = Vec::new();
    let end = Instant::now() + Duration::from_secs(20);
    let mut through_at = None;
    let mut garbage = 0;
    while Instant::now() < end && through_at.is_none_or(|t: Instant| t.elapsed() < Duration::from_millis(700)) {
        for key in &denied {
            dev.publish(key, b"forged".to_vec());
        }
        if through_at.is_none() {
            dev.publish(&own, b"not a swarmloc message".to_vec());
            garbage += 1;
        }
        let until = Instant::now() + Duration::from_millis(100);
        while Instant::now() < until {
            for e in reader.recv(Duration::from_millis(20)) {
                let key = match e {
                    Event::Message { key, message } if message.result.is_err() => key,
                    Event::Token { key, .. } => key,
                    _ => continue,
                };
                if key == own {
                    through_at.get_or_insert_with(Instant::now);
                }
                seen.push(key);
            }
        }
    }
    assert!(through_at.is_some(), "the agent's own key did not get through: {seen:?}");
    for key in denied.iter().chain(&denied_tokens) {
        assert!(!seen.contains(key), "{key} got through the access control");
    }
    drop(dev);
    drop(reader);
    drop(watch);
    let _ = device.stop();
    let _ = agent.stop();
    let log = leader.stop();
    let stopped = log.lines().find(|l| l.contains("leader stopped")).unwrap_or_else(|| panic!("{log}"));
    let wire = swarmloc_cli::commands::launch::logged_json(stopped, "wire").unwrap_or_else(|| panic!("{stopped}"));
    let bad = wire["bad_header"].as_u64().unwrap_or(0);
    assert!(bad >= 1 && bad <= garbage, "{garbage} garbage messages sent: {stopped}");
    drop(router);
    let _ = std::fs::remove_dir_all(&dir);
}
