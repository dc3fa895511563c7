//! Reads the pose table a leader shares on this machine (iceoryx2 shared memory): no network,
//! the latest table as soon as it is written.
//!
//! ```sh
//! cargo run --release -- launch --duration 60s      # prints the swarm's name
//! cargo run --example shm_reader -- launch-4242
//! ```

use std::time::{Duration, Instant};
use swarmloc::protocol::keys::Keys;
use swarmloc::transport::shm::PoseTableReader;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let swarm = std::env::args().nth(1).unwrap_or_else(|| "default".into());
    let keys = Keys::new(&swarm)?;
    // `launch` runs its leaders with iceoryx2's default prefix
    let reader = PoseTableReader::new(None, &keys.shm_service())?;
    let started = Instant::now();
    let mut last_round = None;
    while started.elapsed() < Duration::from_secs(30) {
        if let Some(table) = reader.latest()? {
            if last_round != Some(table.header.round) {
                last_round = Some(table.header.round);
                let age_ms = table.read_unix_us.saturating_sub(table.header.oldest_sent_unix_us) as f64 / 1e3;
                println!("round {}: {} nodes, {age_ms:.1} ms after measuring", table.header.round, table.header.nodes);
                for p in table.records().iter().take(3) {
                    println!("  {:<8} x {:8.2}  y {:8.2}  z {:6.2}", p.id, p.x, p.y, p.z);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Ok(())
}
