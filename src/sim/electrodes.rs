//! The sensing jaws: where the ten electrodes sit, the capacitance each sees, and how the
//! Teensy LC turns that into touchRead counts (with noise, drift and day-to-day offsets).
//!
//! # Capacitance of one electrode
//!
//! An electrode of area `A` faces the container wall across an air gap `g` and a thin
//! contact layer `d_c` (the pad's cover, the air film of an imperfect contact). What it adds
//! over its stray capacitance (pins, cable, the jaw itself) has three parts:
//!
//! * the direct coupling limit `C_pp = eps0 A / (g + d_c + t_w / eps_w) + C_fr exp(-g/L)`:
//!   a parallel plate through gap and wall, plus a fringing term that carries the sensing
//!   range (`L` = 5 mm: most of the response within 10 mm, nothing beyond about 20 mm);
//! * dielectrics (the wall itself, oil, grains, the non-conducting part of honey) in the
//!   fringing field: `x = C_f [(eps_w - 1)(K(g) - K(g + t_w)) + (eps_s - 1) K(g + t_w)]` with
//!   `K(s) = exp(-s/L)` the share of the field beyond distance `s`, saturating towards the
//!   direct limit as `x / (1 + x / C_pp)`: linear in (permittivity - 1) for small contrasts,
//!   bounded by the wall's capacitance for high permittivities;
//! * conductors (water, vinegar, the conducting part of honey) are one equipotential body
//!   behind the wall: the covered area's `C_pp` in series with the body's capacitance to
//!   ground. That body couples to ground through its own self-capacitance and part of the
//!   *other* wetted electrodes' coupling (not every idle pin is held low), and, while a
//!   continuous stream links it to the receiving cup, through that cup too: this is why the
//!   jaw-1 counts of the real water and vinegar pours rise by 8-15 counts while the stream
//!   flows, and why vinegar (more conductive stream) rises more than water.
//!
//! A liquid counts as a conductor to the degree that its charge relaxes faster than the
//! sensor's half-period: share `eta = 1 / (1 + omega eps0 eps_s / sigma)` at
//! `omega = 2 pi 0.5 MHz` (water 0.96, vinegar 0.99, honey 0.67, oil 0). Water and vinegar
//! thus differ mainly through conductivity, by a few counts at rest.
//!
//! # Counts
//!
//! counts = stray + gain_day * 20 counts/pF * capacitance + day offset + drift + noise. The
//! 20 counts/pF scale is an assumption (the TSI of the Teensy LC counts oscillator cycles
//! proportional to the electrode capacitance; 20/pF puts the 30-37 pF of an electrode with
//! its cable at the 550-730 counts recorded). The stray counts per electrode are those of the
//! real recordings with the empty PP cup in the grasp, less the cup's own share.

use crate::rng::Rng;

/// Vacuum permittivity, pF/mm.
pub const EPS0_PF_MM: f64 = 8.854e-3;
/// Electrode height along the container's axis, mm (from the real pours: see `docs/sim.md`).
pub const ELECTRODE_HEIGHT_MM: f64 = 15.0;
/// Electrode width across the jaw, mm.
pub const ELECTRODE_WIDTH_MM: f64 = 25.0;
/// Centre-to-centre distance of neighbouring electrodes, mm.
pub const ELECTRODE_PITCH_MM: f64 = 18.0;
/// Electrodes per jaw.
pub const PER_JAW: usize = 5;
/// Electrode index at each position of a jaw, bottom to top. Jaw 1 (e0-e4) is the side the
/// container tips towards. The order is the one the real pours show: as the cup tilts, jaw 1's
/// electrodes fill in the order e2, e3, e0 (e4 and e1 are under water from the start) and
/// empty last-to-first e4, e1, e2, e3/e0 when the cup drains; jaw 2's empty e7, e6, e5.
pub const JAW_ORDER: [[usize; PER_JAW]; 2] = [[4, 1, 2, 3, 0], [5, 6, 7, 8, 9]];
/// touchRead counts per pF.
pub const COUNTS_PER_PF: f64 = 20.0;
/// Counts of each electrode with nothing in front of it: the real recordings' empty-PP-cup
/// means (last 5 s of the 40 pours) less what this model says the empty cup adds (about 3
/// counts), so that a simulated empty PP cup reads what the real one did.
pub const STRAY_COUNTS: [f64; 10] = [
    596.7, 605.7, 728.2, 627.3, 711.3, 536.2, 549.9, 662.5, 552.5, 678.5,
];

/// Sensing range constant `L`, mm.
pub const RANGE_MM: f64 = 5.0;
/// Fringing capacitance per unit of (permittivity - 1) filling the sensed half-space, pF.
pub const FRINGE_PF: f64 = 0.70;
/// Fringing part of the direct coupling limit at zero gap, pF.
pub const FAR_FRINGE_PF: f64 = 0.3;
/// Depth over which a conducting layer behind the wall reaches its full coupling, mm: a
/// draining film of water couples less than a deep pool (the real jaw-1 counts fall
/// gradually, not at once, as the last 20 g run out).
pub const CONDUCTOR_DEPTH_MM: f64 = 2.0;
/// Sensor angular frequency for the conductor share, rad/s.
pub const SENSOR_OMEGA: f64 = std::f64::consts::TAU * 0.5e6;
/// Self-capacitance of 150 ml of conducting liquid to the surroundings, pF.
pub const BODY_SELF_PF: f64 = 8.0;
/// Coupling of a conducting content to ground through the bottom of the container (to the
/// gripper's palm and the arm below it), pF, in full while the content covers the bottom and
/// the bottom faces down (scaled by the wet share of the bottom and the cosine of the tilt):
/// the real water's fully covered electrodes read 8-10 counts more at rest than once the cup
/// has tilted towards pouring.
pub const BOTTOM_BODY_PF: f64 = 8.0;
/// Share of the other wetted electrodes' coupling that reaches ground (the pins not being
/// measured are not all held low).
pub const OTHERS_TO_GROUND: f64 = 0.3;

/// Electrode area, mm².
pub fn electrode_area_mm2() -> f64 {
    ELECTRODE_HEIGHT_MM * ELECTRODE_WIDTH_MM
}

/// Physical position (0 = bottom) and jaw (0 or 1) of electrode `e`.
pub fn position_of(e: usize) -> (usize, usize) {
    for (jaw, order) in JAW_ORDER.iter().enumerate() {
        if let Some(p) = order.iter().position(|&x| x == e) {
            return (jaw, p);
        }
    }
    panic!("electrode {e} out of range");
}

/// Share of a liquid that acts as a conductor at the sensor's frequency.
pub fn conductor_share(permittivity: f64, conductivity_s_m: f64) -> f64 {
    let tau = 8.854e-12 * permittivity / conductivity_s_m.max(1e-30);
    1.0 / (1.0 + SENSOR_OMEGA * tau)
}

/// Series combination of two capacitances.
#[inline]
pub fn series(a: f64, b: f64) -> f64 {
    if a <= 0.0 || b <= 0.0 {
        0.0
    } else {
        a * b / (a + b)
    }
}

/// What is in front of one electrode at an instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Facing {
    /// Air gap to the wall's outer surface, mm.
    pub gap_mm: f64,
    /// Contact layer, mm.
    pub contact_mm: f64,
    /// Share of the electrode facing the wall (0 above the rim).
    pub wall_share: f64,
    /// Share of the electrode with content behind the wall.
    pub wetted: f64,
    /// Extra dielectric share from a draining film (0..1, already weighted).
    pub film: f64,
    /// How much of a half-space the content's layer behind the wall amounts to for the
    /// fringing field (0..1: `1 - exp(-depth / RANGE_MM)`; 1 for a deep content).
    pub depth_dielectric: f64,
    /// The same for a conducting layer, which thins out electrically only when it is a film
    /// (`1 - exp(-depth / CONDUCTOR_DEPTH_MM)`).
    pub depth_conductor: f64,
}

/// The wall and the content.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Media {
    /// Wall thickness, mm.
    pub wall_mm: f64,
    /// Wall permittivity.
    pub wall_eps: f64,
    /// Content permittivity (packing and moisture included).
    pub content_eps: f64,
    /// Conductor share of the content (see [`conductor_share`]).
    pub eta: f64,
}

/// The direct coupling limit `C_pp` through gap, contact layer and wall, pF.
#[inline]
pub fn direct_pf(gap_mm: f64, contact_mm: f64, m: &Media) -> f64 {
    let d = gap_mm + contact_mm + m.wall_mm / m.wall_eps;
    EPS0_PF_MM * electrode_area_mm2() / d + FAR_FRINGE_PF * (-gap_mm / RANGE_MM).exp()
}

/// Capacitance one electrode adds over its stray value, pF. `body_pf` is the conducting
/// body's capacitance to ground excluding this electrode (ignored when `eta` is 0).
pub fn added_pf(f: &Facing, m: &Media, body_pf: f64) -> f64 {
    if f.wall_share <= 0.0 {
        return 0.0;
    }
    let g = f.gap_mm.max(0.0);
    let cpp = direct_pf(g, f.contact_mm, m);
    let k_in = (-g / RANGE_MM).exp();
    let k_out = (-(g + m.wall_mm) / RANGE_MM).exp();
    let wall = FRINGE_PF * (m.wall_eps - 1.0) * (k_in - k_out);
    let content = FRINGE_PF * (m.content_eps - 1.0) * k_out * f.depth_dielectric.clamp(0.0, 1.0);
    let sat = |x: f64| x / (1.0 + x / cpp);
    let dry = sat(wall);
    let wet = sat(wall + content);
    let wetted = f.wetted.clamp(0.0, 1.0);
    let film = f.film.clamp(0.0, 1.0) * (1.0 - wetted) * (1.0 - m.eta);
    let dielectric = (1.0 - wetted) * dry + wetted * (1.0 - m.eta) * wet + film * (wet - dry);
    let conductor = if m.eta > 0.0 && wetted > 0.0 {
        m.eta * series(wetted * cpp * f.depth_conductor.clamp(0.0, 1.0), body_pf)
    } else {
        0.0
    };
    f.wall_share * (dielectric + conductor)
}

/// Per-day and per-trial state of the sensing boards: offsets, gain, drift, noise, spikes.
/// Every draw comes from its own stream, so the same seed gives the same counts.
#[derive(Debug, Clone)]
pub struct Boards {
    /// Offset of each electrode on this day, counts.
    day_offset: [f64; 10],
    /// Sensitivity of this day (humidity, temperature), multiplies the capacitance.
    day_gain: f64,
    /// Slow drift of each electrode, counts (Ornstein-Uhlenbeck).
    drift: [f64; 10],
    /// Time of the last drift update, s.
    drift_t: f64,
    noise: Rng,
}

/// White noise per sample, counts rms (with the rounding to whole counts the recorded 0.6).
pub const NOISE_COUNTS: f64 = 0.5;
/// Share of the other pins' load on the same board that shows in a pin's counts (the real
/// recordings' top electrodes, which no content reaches, read 2-4 counts more while the
/// others are loaded).
pub const CROSSTALK: f64 = 0.01;
/// Probability of a spike per electrode and sample (the real pours show almost none).
pub const SPIKE_PROBABILITY: f64 = 2e-5;
/// Spread of the electrodes' offsets between days, counts.
pub const DAY_OFFSET_COUNTS: f64 = 3.0;
/// Spread of the common sensitivity between days (relative).
pub const DAY_GAIN_SPREAD: f64 = 0.015;
/// Within-day drift of each electrode per trial of the day (warming up), counts.
pub const DRIFT_PER_ITERATION_COUNTS: f64 = 0.15;
/// Stationary spread and time constant of the within-trial drift.
pub const DRIFT_COUNTS: f64 = 0.3;
/// Time constant of the within-trial drift (an Ornstein-Uhlenbeck process), s.
pub const DRIFT_TAU_S: f64 = 40.0;

/// A fixed seed for the rig's day-to-day variation: days are a property of the rig, shared by
/// every trial recorded on them, not of one trial's seed.
const RIG_SEED: u64 = 0x5EED_CA9A_C17E_0001;

impl Boards {
    /// The boards on `day`, at the `iteration`-th trial of that day; `rng` seeds the trial's
    /// noise and drift.
    pub fn new(day: u32, iteration: u32, rng: &mut Rng) -> Boards {
        let mut d = Rng::seed_from_u64(RIG_SEED ^ (u64::from(day) + 1).wrapping_mul(0x9E37_79B9));
        let common = d.normal() * DAY_OFFSET_COUNTS;
        let mut day_offset = [0.0; 10];
        let mut slope = [0.0; 10];
        for e in 0..10 {
            day_offset[e] = common + d.normal() * DAY_OFFSET_COUNTS;
            slope[e] = DRIFT_PER_ITERATION_COUNTS * (1.0 + 0.5 * d.normal());
        }
        let mut day_gain = 1.0 + d.normal() * DAY_GAIN_SPREAD;
        if day == 0 {
            // Day 0 is the day the stray counts were measured: no offset, unit gain.
            day_offset = [0.0; 10];
            day_gain = 1.0;
        }
        let mut noise = rng.fork(0xB0A2D);
        let mut drift = [0.0; 10];
        for e in 0..10 {
            day_offset[e] += slope[e] * f64::from(iteration);
            drift[e] = noise.normal() * DRIFT_COUNTS;
        }
        Boards {
            day_offset,
            day_gain,
            drift,
            drift_t: 0.0,
            noise,
        }
    }

    /// One touchRead sample of every electrode at time `t_s`, given the capacitance each adds
    /// over its stray value (pF).
    pub fn sample(&mut self, t_s: f64, added_pf: &[f64; 10]) -> [u16; 10] {
        // Each board's reading of one pin shifts a little with the load on its other pins.
        let board = |e: usize| if e < 5 { 0..5 } else { 5..10 };
        let mut load = [0.0; 10];
        for (e, l) in load.iter_mut().enumerate() {
            let total: f64 = board(e).map(|k| added_pf[k]).sum();
            *l = added_pf[e] + CROSSTALK * (total - added_pf[e]);
        }
        let dt = (t_s - self.drift_t).max(0.0);
        self.drift_t = t_s;
        let a = (-dt / DRIFT_TAU_S).exp();
        let b = DRIFT_COUNTS * (1.0 - a * a).sqrt();
        let mut out = [0u16; 10];
        for e in 0..10 {
            self.drift[e] = self.drift[e] * a + b * self.noise.normal();
            let mut x = STRAY_COUNTS[e]
                + self.day_offset[e]
                + self.drift[e]
                + self.day_gain * COUNTS_PER_PF * load[e]
                + NOISE_COUNTS * self.noise.normal();
            if self.noise.uniform_f64() < SPIKE_PROBABILITY {
                let size = 10.0 + 50.0 * self.noise.uniform_f64();
                x += if self.noise.uniform_f64() < 0.5 {
                    -size
                } else {
                    size
                };
            }
            out[e] = x.round().clamp(0.0, f64::from(u16::MAX)) as u16;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pp() -> Media {
        Media {
            wall_mm: 0.6,
            wall_eps: 2.25,
            content_eps: 80.0,
            eta: conductor_share(80.0, 0.05),
        }
    }

    fn facing(gap: f64, wetted: f64) -> Facing {
        Facing {
            gap_mm: gap,
            contact_mm: 0.05,
            wall_share: 1.0,
            wetted,
            film: 0.0,
            depth_dielectric: 1.0,
            depth_conductor: 1.0,
        }
    }

    #[test]
    fn jaw_order_covers_every_electrode_once() {
        let mut seen = [false; 10];
        for (e, seen) in seen.iter_mut().enumerate() {
            let (jaw, p) = position_of(e);
            assert_eq!(JAW_ORDER[jaw][p], e);
            assert!(!*seen);
            *seen = true;
        }
    }

    #[test]
    fn conductor_shares() {
        let water = conductor_share(80.0, 0.05);
        let vinegar = conductor_share(78.0, 0.2);
        let oil = conductor_share(3.0, 1e-11);
        assert!(water > 0.9 && vinegar > water && vinegar < 1.0);
        assert!(oil < 1e-3);
    }

    #[test]
    fn water_at_contact_is_about_150_counts_and_oil_about_25() {
        let body = 40.0;
        let w = added_pf(&facing(0.0, 1.0), &pp(), body) - added_pf(&facing(0.0, 0.0), &pp(), body);
        let oil = Media {
            content_eps: 3.0,
            eta: 0.0,
            ..pp()
        };
        let o = added_pf(&facing(0.0, 1.0), &oil, 0.0) - added_pf(&facing(0.0, 0.0), &oil, 0.0);
        let (wc, oc) = (w * COUNTS_PER_PF, o * COUNTS_PER_PF);
        assert!((140.0..180.0).contains(&wc), "water {wc}");
        assert!((20.0..30.0).contains(&oc), "oil {oc}");
    }

    #[test]
    fn response_falls_with_gap_and_vanishes_beyond_20_mm() {
        let m = pp();
        let mut last = f64::INFINITY;
        for i in 0..=40 {
            let g = i as f64 * 0.5;
            let c = added_pf(&facing(g, 1.0), &m, 40.0);
            assert!(c < last, "{g}");
            last = c;
        }
        let at0 = added_pf(&facing(0.0, 1.0), &m, 40.0);
        let at10 = added_pf(&facing(10.0, 1.0), &m, 40.0);
        let at20 = added_pf(&facing(20.0, 1.0), &m, 40.0);
        assert!(
            at10 < 0.1 * at0 && at20 * COUNTS_PER_PF < 4.0,
            "{at0} {at10} {at20}"
        );
    }

    #[test]
    fn response_rises_with_wetting_and_permittivity() {
        for eps in [1.5, 3.0, 20.0, 80.0] {
            let m = Media {
                content_eps: eps,
                eta: 0.0,
                ..pp()
            };
            let mut last = -1.0;
            for i in 0..=10 {
                let c = added_pf(&facing(0.5, i as f64 / 10.0), &m, 0.0);
                assert!(c > last);
                last = c;
            }
        }
        let low = Media {
            content_eps: 2.0,
            eta: 0.0,
            ..pp()
        };
        let high = Media {
            content_eps: 4.0,
            ..low
        };
        assert!(added_pf(&facing(0.0, 1.0), &high, 0.0) > added_pf(&facing(0.0, 1.0), &low, 0.0));
    }

    #[test]
    fn boards_are_deterministic_and_quiet() {
        let mut r1 = Rng::seed_from_u64(7);
        let mut r2 = Rng::seed_from_u64(7);
        let mut a = Boards::new(1, 3, &mut r1);
        let mut b = Boards::new(1, 3, &mut r2);
        let zero = [0.0; 10];
        let mut sum = 0.0;
        let mut sum2 = 0.0;
        let n = 2000;
        for i in 0..n {
            let t = i as f64 * 0.01;
            let x = a.sample(t, &zero);
            assert_eq!(x, b.sample(t, &zero));
            let v = f64::from(x[9]);
            sum += v;
            sum2 += v * v;
        }
        let mean = sum / n as f64;
        let sd = (sum2 / n as f64 - mean * mean).sqrt();
        assert!(sd < 2.0, "{sd}");
        assert!((mean - STRAY_COUNTS[9]).abs() < 15.0);
    }
}
