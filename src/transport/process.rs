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
