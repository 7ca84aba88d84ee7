//! Physical invariants of the simulator (src/sim): mass conservation, no flow below the lip,
//! monotone electrode response to fill, determinism, inertia, viscosity, speed.

use robocap::sim::world::{World, WorldConfig};
use robocap::sim::{record_pour, simulate_grasp, GraspSimConfig, PourSimConfig};
use robocap::sim::{Container, Substance};

/// The substance's largest comfortable fill of `container` (150 g where it fits).
fn config(container: Container, substance: Substance, seed: u64) -> WorldConfig {
    let mut w = WorldConfig {
        container,
        substance,
        seed,
        ..WorldConfig::default()
    };
    w.fill_g = 150f64.min(0.6 * w.capacity_g());
    w
}

#[test]
fn mass_is_conserved_at_every_step() {
    for s in Substance::ALL {
        let cfg = config(Container::Pp, s, 11);
        let fill = cfg.fill_g;
        let mut w = World::new(cfg);
        w.set_wrist_velocity(12f64.to_radians());
        for k in 0..2500 {
            // Pour, then rotate back at 12 s, with steps of varying length.
            if k == 1200 {
                w.set_wrist_velocity(-30f64.to_radians());
            }
            w.step(if k % 3 == 0 { 0.001 } else { 0.01 });
            let total = w.poured_g() + w.remaining_g() + w.in_flight_g();
            assert!(
                (total - fill).abs() < 1e-9 * fill,
                "{s} step {k}: poured {} + remaining {} + in flight {} = {total} != {fill}",
                w.poured_g(),
                w.remaining_g(),
                w.in_flight_g()
            );
            assert!(w.poured_g() >= 0.0 && w.remaining_g() >= 0.0 && w.in_flight_g() >= 0.0);
        }
        assert!(w.poured_g() > 0.0, "{s} never poured");
    }
}

#[test]
fn nothing_flows_below_the_lip_angle() {
    for c in [Container::Pp, Container::Glass, Container::Paper] {
        for s in Substance::ALL {
            let mut w = World::new(config(c, s, 3));
            let lip = w.lip_angle_rad();
            assert!(
                lip > 0.2 && lip < std::f64::consts::PI,
                "{c} {s}: lip at {lip}"
            );
            // Tilt to 2 degrees short of the lip and hold there.
            let target = lip - 2f64.to_radians();
            w.set_wrist_velocity(20f64.to_radians());
            while w.wrist_angle_rad() < target {
                w.step(0.002);
                assert_eq!(w.outflow_g_s(), 0.0, "{c} {s} at {}", w.wrist_angle_rad());
            }
            w.set_wrist_velocity(0.0);
            for _ in 0..500 {
                w.step(0.01);
                assert_eq!(w.outflow_g_s(), 0.0, "{c} {s} held below the lip");
            }
            assert_eq!(w.poured_g() + w.in_flight_g(), 0.0, "{c} {s}");
        }
    }
}

#[test]
fn liquids_start_to_flow_just_past_the_lip_angle() {
    let mut w = World::new(WorldConfig::default());
    let lip = w.lip_angle_rad();
    w.set_wrist_velocity(9f64.to_radians());
    while w.wrist_angle_rad() < lip + 6f64.to_radians() {
        w.step(0.01);
    }
    assert!(w.poured_g() + w.in_flight_g() > 0.0);
}

#[test]
fn electrode_response_is_monotone_in_fill() {
    for c in [
        Container::Pp,
        Container::Glass,
        Container::Ceramic,
        Container::Styrofoam,
    ] {
        for s in [
            Substance::Water,
            Substance::Oil,
            Substance::Rice,
            Substance::Honey,
        ] {
            let cap = WorldConfig {
                container: c,
                substance: s,
                ..WorldConfig::default()
            }
            .capacity_g();
            let mut last = [0.0f64; 10];
            let mut last_sum = -1.0;
            for i in 0..=16 {
                let fill = cap * 0.85 * f64::from(i) / 16.0;
                let w = World::new(WorldConfig {
                    container: c,
                    substance: s,
                    fill_g: fill,
                    ..WorldConfig::default()
                });
                let pf = w.electrode_capacitance_pf();
                for e in 0..10 {
                    assert!(
                        pf[e] >= last[e] - 1e-9,
                        "{c} {s}: e{e} fell from {} to {} at {fill:.0} g",
                        last[e],
                        pf[e]
                    );
                }
                let sum: f64 = pf.iter().sum();
                assert!(sum > last_sum, "{c} {s}: total did not rise at {fill:.0} g");
                last = pf;
                last_sum = sum;
            }
        }
    }
}

#[test]
fn same_seed_same_trial_other_seed_other_trial() {
    let pour = |seed: u64, s: Substance| {
        record_pour(&PourSimConfig {
            world: WorldConfig {
                substance: s,
                seed,
                ..WorldConfig::default()
            },
            ..PourSimConfig::default()
        })
        .trial
    };
    for s in [Substance::Water, Substance::Rice] {
        assert_eq!(pour(5, s), pour(5, s));
        assert_ne!(pour(5, s).capacitance, pour(6, s).capacitance);
    }
    let grasp = |seed: u64| {
        let mut g = GraspSimConfig::default();
        g.world.seed = seed;
        simulate_grasp(&g)
    };
    assert_eq!(grasp(1), grasp(1));
    assert_ne!(grasp(1).capacitance, grasp(2).capacitance);
    // The world itself, driven by hand.
    let run = || {
        let mut w = World::new(WorldConfig {
            seed: 9,
            ..WorldConfig::default()
        });
        w.set_wrist_velocity(0.2);
        let mut out = Vec::new();
        for _ in 0..1200 {
            w.step(0.01);
            out.push((w.sample_counts(), w.scale_reading_g().to_bits()));
        }
        out
    };
    assert_eq!(run(), run());
}

#[test]
fn flow_goes_on_after_rotate_back_begins() {
    let mut w = World::new(WorldConfig::default());
    w.set_wrist_velocity(9f64.to_radians());
    while w.poured_g() + w.in_flight_g() < 40.0 {
        w.step(0.01);
    }
    let at_back = w.poured_g();
    let left_then = w.remaining_g();
    w.set_wrist_velocity(-30f64.to_radians());
    let mut still_flowing = 0.0;
    for _ in 0..300 {
        w.step(0.01);
        still_flowing += w.outflow_g_s() * 0.01;
    }
    let overpour = w.poured_g() - at_back;
    // Some still leaves the lip, plus what was in the air.
    assert!(still_flowing > 1.0, "{still_flowing}");
    assert!(overpour > 5.0 && overpour < 60.0, "overpour {overpour}");
    assert!(w.remaining_g() > 0.5 * left_then - 60.0);
    assert_eq!(w.in_flight_g(), 0.0);
}

/// Grams poured (ground truth) at `t` of a standard pour of `s`.
fn poured_at(s: Substance, t: f64) -> f64 {
    let rec = record_pour(&PourSimConfig {
        world: WorldConfig {
            substance: s,
            ..WorldConfig::default()
        },
        ..PourSimConfig::default()
    });
    rec.truth.poured_g[(t * 100.0) as usize]
}

#[test]
fn viscous_liquids_lag_water() {
    // Time for the first 100 g to land.
    let t100 = |s: Substance| {
        let rec = record_pour(&PourSimConfig {
            world: WorldConfig {
                substance: s,
                ..WorldConfig::default()
            },
            record_s: 30.0,
            ..PourSimConfig::default()
        });
        rec.truth
            .poured_g
            .iter()
            .position(|&g| g >= 100.0)
            .map(|i| i as f64 / 100.0)
    };
    let water = t100(Substance::Water).unwrap();
    let honey = t100(Substance::Honey).unwrap_or(f64::INFINITY);
    // Oil flows out of a larger volume (lower density), so it starts early, but honey lags.
    assert!(honey > water + 1.0, "water {water} honey {honey}");
    // And honey leaves more behind.
    assert!(poured_at(Substance::Honey, 20.0) < poured_at(Substance::Water, 20.0) - 5.0);
    assert!(poured_at(Substance::Oil, 20.0) < poured_at(Substance::Water, 20.0));
}

#[test]
fn granular_media_wait_for_their_angle_of_repose_and_flow_in_bursts() {
    // Rice and lentils start well after water although they fill the cup higher.
    let onset = |s: Substance, seed: u64| {
        let rec = record_pour(&PourSimConfig {
            world: WorldConfig {
                substance: s,
                seed,
                ..WorldConfig::default()
            },
            ..PourSimConfig::default()
        });
        let i = rec.truth.outflow_g_s.iter().position(|&q| q > 0.0).unwrap();
        (rec.truth.angle_deg[i], rec.truth.outflow_g_s)
    };
    let (water, _) = onset(Substance::Water, 0);
    let (rice, q1) = onset(Substance::Rice, 1);
    let (_, q2) = onset(Substance::Rice, 2);
    assert!(
        rice > water + 20.0,
        "water at {water} deg, rice at {rice} deg"
    );
    // Avalanches are drawn: two seeds give different flows.
    assert_ne!(q1, q2);
}

#[test]
fn the_scale_ends_at_the_poured_mass_times_its_gain() {
    let rec = record_pour(&PourSimConfig {
        weight: robocap::sim::WeightOutput::Held,
        ..PourSimConfig::default()
    });
    let truth = *rec.truth.poured_g.last().unwrap();
    let w = rec.trial.weight.as_ref().unwrap();
    let tail: f64 = w.grams[w.len() - 100..].iter().sum::<f64>() / 100.0;
    assert!(
        (tail - 1.013 * truth).abs() < 1.5,
        "scale {tail} truth {truth}"
    );
    // While the stream lands, the impact pushes the reading above the mass.
    let i = rec.truth.poured_g.iter().position(|&g| g > 60.0).unwrap();
    let raw_above = (i..i + 50)
        .filter(|&k| w.grams[k] > 1.013 * rec.truth.poured_g[k])
        .count();
    assert!(raw_above > 25, "{raw_above}");
}

#[test]
fn a_twenty_second_pour_costs_milliseconds() {
    let cfg = PourSimConfig::default();
    let _ = record_pour(&cfg); // the volume table is built once per container
    let t0 = std::time::Instant::now();
    for seed in 0..5 {
        let mut c = cfg.clone();
        c.world.seed = seed;
        let _ = record_pour(&c);
    }
    let per = t0.elapsed() / 5;
    eprintln!("one 20 s pour (25 s simulated): {per:?}");
    if !cfg!(debug_assertions) {
        assert!(per.as_millis() < 50, "{per:?}");
    }
}

#[test]
fn grasp_closes_in_two_seconds_and_sees_the_content() {
    let mut g = GraspSimConfig::default();
    g.world.grasp_offset_mm = 3.0;
    let t = simulate_grasp(&g);
    assert_eq!(t.capacitance.len(), 200);
    assert!((t.capacitance.t_s[199] - 1.99).abs() < 1e-12);
    let first = t.capacitance.counts[0];
    let last = t.capacitance.counts[199];
    // Water behind the lower electrodes of both jaws once closed.
    for e in [4, 1, 5, 6] {
        assert!(
            last[e] > first[e] + 80.0,
            "e{e}: {} -> {}",
            first[e],
            last[e]
        );
    }
    // An empty cup barely registers.
    let mut empty = GraspSimConfig::default();
    empty.world.fill_g = 0.0;
    let t = simulate_grasp(&empty);
    for e in 0..10 {
        assert!((t.capacitance.counts[199][e] - t.capacitance.counts[0][e]).abs() < 12.0);
    }
}
