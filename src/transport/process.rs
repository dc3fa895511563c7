//! A runtime process's life around its transport: when it stops (Ctrl-C, SIGTERM, or, for the
//! children of `swarmloc launch`, its parent closing its stdin) and where it logs.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// A flag set on Ctrl-C or SIGTERM, and (when `stdin_eof`) when stdin closes — a process started
/// by `swarmloc launch` stops when its parent goes away.
pub fn stop_signal(stdin_eof: bool) -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        rt.block_on(async {
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => return,
            };
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = term.recv() => {}
            }
        });
        s.store(true, Ordering::Relaxed);
    });
    if stdin_eof {
        let s = stop.clone();
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            let mut stdin = std::io::stdin();
            while matches!(std::io::Read::read(&mut stdin, &mut buf), Ok(n) if n > 0) {}
            s.store(true, Ordering::Relaxed);
        });
    }
    stop
}

/// Logs to stderr, filtered by `RUST_LOG` (default: warnings), colours on a terminal: what every
/// binary of the project installs first.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .try_init();
}

/// CPU time this process has used, all threads, user and system (ms), from Linux's
/// `/proc/self/stat`; `None` elsewhere.
pub fn cpu_time_ms() -> Option<f64> {
    cpu_ms_of(&std::fs::read_to_string("/proc/self/stat").ok()?)
}

/// `utime + stime` of a `/proc/<pid>/stat` line, in its fixed 100 Hz ticks, as ms.
fn cpu_ms_of(stat: &str) -> Option<f64> {
    // the fields after the command name (which may hold spaces and parentheses)
    let rest = &stat[stat.rfind(')')? + 1..];
    let mut f = rest.split_whitespace().skip(11);
    let (utime, stime): (u64, u64) = (f.next()?.parse().ok()?, f.next()?.parse().ok()?);
    Some((utime + stime) as f64 * 10.0)
}

#[cfg(test)]
mod tests {
    #[test]
    fn cpu_time_is_read_past_a_command_name_with_spaces() {
        let line = "4242 (swarm loc (x)) S 1 4242 4242 0 -1 4194560 900 0 0 0 123 45 0 0 20 0 9 0 77";
        assert_eq!(super::cpu_ms_of(line), Some(1680.0));
        assert_eq!(super::cpu_ms_of("garbage"), None);
        assert!(super::cpu_time_ms().is_some(), "Linux has /proc/self/stat");
    }
}
