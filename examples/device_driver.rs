//! A device driver: starts `swarmloc-agent --stdin` as its child, writes the radio's ranges to
//! it as SPEC records (JSON Lines), and reads back which peers its leader wants measured.
//!
//! ```sh
//! cargo build --release                              # builds target/release/swarmloc
//! cargo run --example device_driver -- target/release/swarmloc tcp/127.0.0.1:42301
//! ```
//! (The second argument is a swarm member's endpoint, as `swarmloc launch` prints it.)

use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let program = args.next().unwrap_or_else(|| "target/release/swarmloc".into());
    let mut agent = Command::new(&program);
    agent.args(["agent", "--stdin", "--id", "dev-1", "--swarm", "default"]);
    if let Some(endpoint) = args.next() {
        agent.args(["--mode", "client", "--connect", &endpoint]);
    }
    let mut child = agent.stdin(Stdio::piped()).stdout(Stdio::piped()).spawn()?;
    let mut to_agent = child.stdin.take().ok_or("no stdin")?;
    let from_agent = BufReader::new(child.stdout.take().ok_or("no stdout")?);
    // the agent's stdout: `{"type":"schedule",...}` lines (and pose records with --print-pose)
    std::thread::spawn(move || {
        for line in from_agent.lines().map_while(Result::ok) {
            println!("agent says: {line}");
        }
    });
    let started = Instant::now();
    let mut t = 0.0;
    while started.elapsed() < Duration::from_secs(5) {
        // what the radio measured: one two-way exchange with each of two peers, one with an angle
        let a = serde_json::json!({"type": "range", "t": t, "from": "dev-1", "to": "n01", "range_m": 4.2});
        let b = serde_json::json!({"type": "range", "t": t, "from": "dev-1", "to": "n02", "range_m": 7.9,
            "azimuth_rad": 0.3, "elevation_rad": -0.1});
        writeln!(to_agent, "{a}")?;
        writeln!(to_agent, "{b}")?;
        t += 0.05;
        std::thread::sleep(Duration::from_millis(50));
    }
    drop(to_agent); // the agent stops when its driver closes stdin
    child.wait()?;
    Ok(())
}
