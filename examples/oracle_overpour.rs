//! What still flows after rotate-back when the stop is perfect: each simulated pour rotates
//! back the moment the simulator's truth says `x` grams have left the cup, at several fills and
//! seeds, and prints the overpour (final - x), the outflow rate and the tilt at that moment.
//! No PWP is involved: this is the floor an overpour polynomial in `x` alone can reach.
//! `cargo run --release --example oracle_overpour` (docs/pour-eval.md).

use robocap::sim::pour::{record_pour, PourSimConfig};
use robocap::sim::world::WorldConfig;
use robocap::sim::Substance;
fn main() {
    for s in [
        Substance::Water,
        Substance::Oil,
        Substance::Rice,
        Substance::Lentils,
        Substance::Vinegar,
    ] {
        println!("== {}", s.name());
        for x in [30.0, 60.0, 90.0, 120.0] {
            let mut line = format!("x={x:>4}: ");
            for fill in [130.0, 150.0, 170.0] {
                if fill < x + 15.0 {
                    line.push_str("      -      ");
                    continue;
                }
                let mut ops = vec![];
                for seed in 0..3u64 {
                    let world = WorldConfig {
                        substance: s,
                        fill_g: fill,
                        seed: 1000 + seed,
                        ..WorldConfig::default()
                    };
                    let base = PourSimConfig {
                        world: world.clone(),
                        record_s: 25.0,
                        ..PourSimConfig::default()
                    };
                    let full = record_pour(&base);
                    let tr = &full.truth;
                    let k = (0..tr.t_s.len()).find(|&k| tr.poured_g[k] + tr.in_flight_g[k] >= x);
                    let Some(k) = k else { continue };
                    let cfg = PourSimConfig {
                        rotate_back_at_s: Some(tr.t_s[k]),
                        ..base.clone()
                    };
                    let r = record_pour(&cfg);
                    let fin =
                        *r.truth.poured_g.last().unwrap() + r.truth.in_flight_g.last().unwrap();
                    ops.push((fin - x, tr.outflow_g_s[k], tr.angle_deg[k]));
                }
                let m: f64 = ops.iter().map(|o| o.0).sum::<f64>() / ops.len() as f64;
                let q: f64 = ops.iter().map(|o| o.1).sum::<f64>() / ops.len() as f64;
                let a: f64 = ops.iter().map(|o| o.2).sum::<f64>() / ops.len() as f64;
                line.push_str(&format!("f{fill}: op {m:5.1} q {q:5.1} a {a:5.1} | "));
            }
            println!("{line}");
        }
    }
}
