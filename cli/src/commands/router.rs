//! `swarmloc router`: a zenoh router, the one place a swarm's clients meet (mutual TLS and
//! access control from `swarmloc certs`; `--insecure` on loopback only).

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::Duration;
use swarmloc::transport::process::stop_signal;
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};

#[derive(Args, Debug)]
pub struct RouterArgs {
    /// Endpoints to listen on [default: the --zenoh-config file's, else tcp/127.0.0.1:7447]
    #[arg(long)]
    pub listen: Vec<String>,
    /// Routers of other sites to link to (e.g. quic/10.0.1.1:7448): one swarm over several
    /// networks, each site's processes connected to its own router
    #[arg(long)]
    pub connect: Vec<String>,
    /// A zenoh JSON5 config: the router-<id>.json5 `swarmloc certs issue --role router` wrote
    /// (mutual TLS, access control)
    #[arg(long)]
    pub zenoh_config: Option<PathBuf>,
    /// Run without TLS and access control (loopback only)
    #[arg(long)]
    pub insecure: bool,
}

pub fn run(a: RouterArgs) -> Result<()> {
    let listen = if a.listen.is_empty() && a.zenoh_config.is_none() {
        vec!["tcp/127.0.0.1:7447".to_string()]
    } else {
        a.listen.clone()
    };
    let z = ZenohArgs {
        mode: Some("router".into()),
        listen,
        connect: a.connect.clone(),
        zenoh_config: a.zenoh_config.clone(),
        multicast: false,
        insecure: a.insecure,
    };
    let stop = stop_signal(true);
    let router = ZenohTransport::open(&z)?;
    println!("zenoh router {} listening on {}", router.id(), router.locators().join(", "));
    while !stop.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(router);
    Ok(())
}
