//! Hosts emulated on one machine for `launch --hosts H`: each its own network namespace on a
//! private bridge (its own address, as a separate machine has), and its own CPU quota (a
//! cgroup), so that what runs on it competes only for its share of the machine. Linux only,
//! and root only (namespaces and cgroups); everything made is removed when dropped.

use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::process::Command;

/// The emulated hosts of one launch.
pub struct EmulatedHosts {
    /// Network namespace names, one per host.
    namespaces: Vec<String>,
    bridge: String,
    /// `10.<a>.<b>`: host `h` is `10.<a>.<b>.<h + 1>`.
    subnet: String,
    /// Each host's cgroup directory, when CPU quotas could be set.
    cgroups: Vec<PathBuf>,
    /// Each host's CPU quota (cores).
    pub cpus: f64,
}

/// Runs `ip` with `args`; an error says which command failed and why.
fn ip(args: &[&str]) -> Result<()> {
    let out = Command::new("ip").args(args).output().context("running ip(8) (iproute2)")?;
    if !out.status.success() {
        bail!("ip {}: {}", args.join(" "), String::from_utf8_lossy(&out.stderr).trim());
    }
    Ok(())
}

/// Why hosts cannot be emulated here (`None`: they can).
pub fn unsupported() -> Option<String> {
    if !cfg!(target_os = "linux") {
        return Some("emulated hosts need Linux (network namespaces, cgroups)".into());
    }
    let root = std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("Uid:")).map(|l| l.split_whitespace().nth(1) == Some("0")))
        .unwrap_or(false);
    if !root {
        return Some("emulated hosts need root (network namespaces and cgroups)".into());
    }
    if Command::new("ip").arg("-V").output().is_err() {
        return Some("emulated hosts need ip(8) from iproute2".into());
    }
    None
}

impl EmulatedHosts {
    /// `count` hosts of `cpus` cores each, named after `tag` (unique per launch: its pid).
    pub fn create(tag: u32, count: usize, cpus: f64) -> Result<Self> {
        if let Some(why) = unsupported() {
            bail!("{why}");
        }
        if count == 0 || count > 250 {
            bail!("--hosts: {count} hosts (1 to 250)");
        }
        sweep_stale();
        let subnet = format!("10.{}.{}", 200 + (tag >> 8) % 50, tag % 256);
        let mut hosts = Self {
            namespaces: Vec::new(),
            bridge: format!("slb{}", tag % 100_000_000),
            subnet,
            cgroups: Vec::new(),
            cpus,
        };
        // (on an error, what was made so far is removed when `hosts` is dropped)
        ip(&["link", "add", &hosts.bridge, "type", "bridge"])?;
        let gateway = format!("{}.254/24", hosts.subnet);
        ip(&["addr", "add", &gateway, "dev", &hosts.bridge])?;
        ip(&["link", "set", &hosts.bridge, "up"])?;
        for h in 0..count {
            let ns = format!("swarmloc-{tag}-h{h}");
            ip(&["netns", "add", &ns])?;
            hosts.namespaces.push(ns.clone());
            let outside = format!("slv{}h{h}", tag % 100_000);
            ip(&["link", "add", &outside, "type", "veth", "peer", "name", "eth0", "netns", &ns])?;
            ip(&["link", "set", &outside, "master", &hosts.bridge])?;
            ip(&["link", "set", &outside, "up"])?;
            let addr = format!("{}/24", hosts.address(h));
            ip(&["-n", &ns, "addr", "add", &addr, "dev", "eth0"])?;
            ip(&["-n", &ns, "link", "set", "eth0", "up"])?;
            ip(&["-n", &ns, "link", "set", "lo", "up"])?;
            ip(&["-n", &ns, "route", "add", "default", "via", &format!("{}.254", hosts.subnet)])?;
        }
        hosts.cgroups = quota_cgroups(tag, count, cpus)?;
        Ok(hosts)
    }

    pub fn count(&self) -> usize {
        self.namespaces.len()
    }

    /// Host `h`'s address on the bridge.
    pub fn address(&self, h: usize) -> String {
        format!("{}.{}", self.subnet, h + 1)
    }

    /// A command that runs `exe` on host `h` (in its network namespace).
    pub fn command(&self, h: usize, exe: &std::path::Path) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.namespaces[h]]).arg(exe);
        c
    }

    /// Puts process `pid` (and the threads it starts) under host `h`'s CPU quota.
    pub fn confine(&self, h: usize, pid: u32) -> Result<()> {
        if let Some(dir) = self.cgroups.get(h) {
            let procs = dir.join("cgroup.procs");
            std::fs::write(&procs, pid.to_string()).with_context(|| format!("writing {}", procs.display()))?;
        }
        Ok(())
    }
}

/// Removes what launches that are gone left behind (killed before they could clean up): the
/// namespaces, bridges and cgroups named after a process id that no longer runs.
fn sweep_stale() {
    let gone = |pid: &str| pid.parse::<u32>().is_ok_and(|p| !std::path::Path::new(&format!("/proc/{p}")).exists());
    let of =
        |name: &str| name.strip_prefix("swarmloc-").and_then(|r| r.split_once("-h")).map(|(pid, _)| pid.to_string());
    if let Ok(out) = Command::new("ip").args(["netns", "list"]).output() {
        for ns in String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| l.split_whitespace().next()) {
            if of(ns).is_some_and(|pid| gone(&pid)) {
                tracing::info!(namespace = ns, "removing an emulated host a stopped launch left behind");
                let _ = ip(&["netns", "del", ns]);
            }
        }
    }
    if let Ok(out) = Command::new("ip").args(["-br", "link"]).output() {
        for name in String::from_utf8_lossy(&out.stdout).lines().filter_map(|l| l.split_whitespace().next()) {
            if name.strip_prefix("slb").is_some_and(gone) {
                let _ = ip(&["link", "del", name]);
            }
        }
    }
    for base in ["/sys/fs/cgroup", "/sys/fs/cgroup/cpu"] {
        for e in std::fs::read_dir(base).into_iter().flatten().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if of(&name).is_some_and(|pid| gone(&pid)) {
                let _ = std::fs::remove_dir(e.path());
            }
        }
    }
}

/// One cgroup per host with a CPU quota of `cpus` cores (cgroup v2's `cpu.max`, else v1's
/// `cpu.cfs_quota_us`).
fn quota_cgroups(tag: u32, count: usize, cpus: f64) -> Result<Vec<PathBuf>> {
    let period = 100_000u64;
    let quota = ((cpus * period as f64).round() as u64).max(1000);
    let v2 = std::path::Path::new("/sys/fs/cgroup/cgroup.controllers").exists();
    let base = if v2 { PathBuf::from("/sys/fs/cgroup") } else { PathBuf::from("/sys/fs/cgroup/cpu") };
    if !base.exists() {
        bail!("no cgroup CPU controller at {}: CPU quotas cannot be set", base.display());
    }
    if v2 {
        // the cpu controller must be enabled for the children of the root
        let _ = std::fs::write(base.join("cgroup.subtree_control"), "+cpu");
    }
    let mut dirs = Vec::new();
    for h in 0..count {
        let dir = base.join(format!("swarmloc-{tag}-h{h}"));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating the cgroup {}", dir.display()))?;
        dirs.push(dir.clone());
        let (file, value) =
            if v2 { ("cpu.max", format!("{quota} {period}")) } else { ("cpu.cfs_quota_us", quota.to_string()) };
        if !v2 {
            std::fs::write(dir.join("cpu.cfs_period_us"), period.to_string())
                .with_context(|| format!("setting {}", dir.join("cpu.cfs_period_us").display()))?;
        }
        std::fs::write(dir.join(file), value).with_context(|| format!("setting {}", dir.join(file).display()))?;
    }
    Ok(dirs)
}

impl Drop for EmulatedHosts {
    /// Removes the namespaces (their links go with them), the bridge and the cgroups (once the
    /// processes in them are gone).
    fn drop(&mut self) {
        for ns in &self.namespaces {
            if let Err(e) = ip(&["netns", "del", ns]) {
                tracing::warn!(error = %e, "removing an emulated host's namespace");
            }
        }
        let _ = ip(&["link", "del", &self.bridge]);
        for dir in &self.cgroups {
            // a process killed just now leaves its cgroup a moment later
            for _ in 0..50 {
                if std::fs::remove_dir(dir).is_ok() || !dir.exists() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
        }
    }
}
