//! A virtual wall at q2 = 0.3 rad: free motion below it (no force), a
//! spring of K = 0.02 N m/rad and a damper of D = 2e-4 N m s/rad beyond it,
//! streamed to axis 0 of a running stack once per state it sees.
//!
//!     cargo run --release -p sea-client --example virtual_wall -- --prefix default [--seconds S]

use std::time::{Duration, Instant};

use sea_client::{Client, ClientError, Reference};

/// Where the wall is, rad.
const WALL_RAD: f64 = 0.3;
/// Its stiffness, N m/rad, and damping, N m s/rad.
const K: f64 = 0.02;
const D: f64 = 2e-4;

fn main() -> Result<(), ClientError> {
    let args: Vec<String> = std::env::args().collect();
    let value = |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let prefix = value("--prefix").unwrap_or_else(|| "default".into());
    let seconds: f64 = value("--seconds").and_then(|s| s.parse().ok()).unwrap_or(f64::INFINITY);
    let mut client = Client::connect(&prefix, "virtual-wall")?;
    // A hiccup of this program shorter than this is no silence.
    client.set_validity(0.2);
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let state = client.next_state(Duration::from_secs(1))?;
        let q = state[0].q2_rad;
        // Beyond the wall: impedance about it (it pushes back); below it: no force.
        let r = if q > WALL_RAD { Reference::impedance(WALL_RAD, K, D) } else { Reference::force(0.0) };
        client.command(0, r)?;
        for refusal in client.refusals()? {
            eprintln!("refused: {refusal}");
        }
    }
    Ok(())
}
