//! Subscribes to a swarm's pose stream over zenoh and prints each table as it arrives.
//!
//! ```sh
//! cargo run --release -- launch --duration 60s      # prints the swarm, a reader's config, the endpoint
//! cargo run --example pose_subscriber -- launch-4242 /tmp/swarmloc-launch-4242/certs/reader-watch.json5 quic/127.0.0.1:42301
//! cargo run --example pose_subscriber -- launch-4242 tcp/127.0.0.1:42301   # a launch --insecure
//! ```

use std::time::{Duration, Instant};
use swarmloc::protocol::keys::Keys;
use swarmloc::protocol::wire::{Message, WireStats};
use swarmloc::transport::zenoh::{ZenohArgs, ZenohTransport};
use swarmloc::transport::{Event, Transport};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let swarm = args.next().unwrap_or_else(|| "default".into());
    let next = args.next();
    // a reader's configuration (`swarmloc certs issue --role reader`, or the one `launch` writes)
    // and the router's endpoint; or, for a swarm run with --insecure, its endpoint on loopback
    let zenoh = match next {
        Some(config) if config.ends_with(".json5") => ZenohArgs {
            zenoh_config: Some(config.into()),
            connect: args.next().into_iter().collect(),
            ..ZenohArgs::default()
        },
        endpoint => ZenohArgs {
            mode: Some(if endpoint.is_some() { "client" } else { "peer" }.into()),
            connect: endpoint.into_iter().collect(),
            insecure: true,
            ..ZenohArgs::default()
        },
    };
    let keys = Keys::new(&swarm)?;
    let mut transport = ZenohTransport::open(&zenoh)?;
    transport.subscribe(&keys.poses())?;
    let mut stats = WireStats::default();
    let started = Instant::now();
    let mut tables = 0;
    while tables < 10 && started.elapsed() < Duration::from_secs(30) {
        for event in transport.recv(Duration::from_millis(100)) {
            let Event::Message { key, message } = event else { continue };
            // a message that does not decode is counted and dropped, never trusted
            let Some(Message::Poses(table)) = stats.count(&key, message) else { continue };
            tables += 1;
            println!("round {} from {}: {} poses", table.round, table.term.leader, table.poses.len());
            for p in table.poses.iter().take(3) {
                let [x, y, z] = p.position;
                println!("  {:<8} x {x:8.2}  y {y:8.2}  z {z:6.2}  σ {:?}", p.id, p.std_m);
            }
        }
    }
    println!("{tables} tables, {} messages dropped", stats.dropped());
    Ok(())
}
