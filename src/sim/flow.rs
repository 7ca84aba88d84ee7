//! What the content does while the container tilts: its surface, the outflow over the lip,
//! the film a viscous liquid leaves, and the flight of what has left to the receiving cup.
//!
//! * Liquids: the surface is level in the world, but lags the container's tilt by a first-order
//!   time constant that grows with viscosity (sloshing settles, honey takes seconds). Outflow
//!   is a weir over the circular lip: with head `h` above the lip's lowest point,
//!   `Q = C_d (pi/2) sqrt(g R) h²` (the integral of `sqrt(2 g (h - s))` over a circular
//!   segment's chord), with `C_d` falling at low Reynolds numbers and, in series, the viscous
//!   (lubrication) limit `Q_v = g b h³ / (3 nu)` over the chord width `b`. Because the head is
//!   the surface's height above the lip, flow goes on after the rotation stops or reverses
//!   until the surface has dropped below the lip: the liquid's inertia as far as the pour is
//!   concerned.
//! * Granular media: the bed's surface keeps its orientation in the container until its slope
//!   exceeds the static angle of repose (drawn afresh for every avalanche), then avalanches
//!   down to the dynamic angle with a short time constant. Grains above the lip flow by the
//!   same weir law less an empty annulus of one grain diameter (after Beverloo), so flow
//!   is gated by the angle of repose and comes in bursts. As the tilt grows the bed comes to
//!   rest on the pouring-side wall and the angle it holds falls towards the wall friction
//!   angle; once that wall slopes down towards the lip steeply enough the bed slides out over
//!   it as a block, so it empties faster than a liquid once it flows, as rice and lentils do
//!   in the real pours.
//! * Films: as a liquid leaves, a film proportional to the wetted wall stays behind and
//!   drains back into the bulk with a time constant; a residual never drains. This is oil's
//!   long tail on the scale and its lower total.
//!
//! Mass is conserved exactly: every gram is in the bulk, the film, in flight or in the cup.

use super::geometry::VolumeTable;
use super::materials::{Flow, Substance, SubstanceSpec};
use crate::rng::Rng;
use std::collections::VecDeque;

/// Gravity, mm/s².
pub const G_MM_S2: f64 = 9810.0;
/// Discharge coefficient of the sharp lip for water.
pub const WEIR_CD: f64 = 1.0;
/// Reynolds number at which the discharge coefficient has halved.
pub const WEIR_RE_HALF: f64 = 5.0;
/// Discharge coefficient of granular flow over the lip.
pub const GRANULAR_CD: f64 = 2.0;
/// Beverloo's empty annulus, grain diameters.
pub const BEVERLOO_K: f64 = 1.0;
/// Avalanche time constant, s.
pub const AVALANCHE_TAU_S: f64 = 0.08;
/// Surface lag of a liquid: `tau = SLOSH_TAU_S + SLOSH_VISCOUS * sqrt(nu [m²/s])`, s.
pub const SLOSH_TAU_S: f64 = 0.08;
/// The viscous part of the surface lag, s per `sqrt(m²/s)` (see [`SLOSH_TAU_S`]).
pub const SLOSH_VISCOUS: f64 = 10.0;
/// Wall inclination over which a sliding bed goes from holding to sliding freely, deg.
pub const SLIDE_RAMP_DEG: f64 = 20.0;
/// Tilts over which a granular bed's weight moves from the bottom onto the pouring-side
/// wall, deg.
pub const WALL_RAMP_DEG: (f64, f64) = (45.0, 115.0);

/// State of the content.
#[derive(Debug, Clone)]
pub struct Content {
    substance: Substance,
    spec: SubstanceSpec,
    /// Bulk density used for volumes, g/mm³.
    density_g_mm3: f64,
    fill_g: f64,
    bulk_g: f64,
    film_g: f64,
    film_made_g: f64,
    film_total_g: f64,
    out_g: f64,
    /// Orientation of the surface plane in the container frame, rad.
    psi: f64,
    avalanching: bool,
    /// Static angle of repose for the next avalanche, deg.
    threshold_deg: f64,
    /// Multiplier of the granular flow for the current burst.
    burst: f64,
    rng: Rng,
    /// Grams per second over the lip in the last step.
    outflow_g_s: f64,
    /// Head above the lip in the last step, mm.
    head_mm: f64,
}

impl Content {
    /// `fill_g` of `substance`, at rest and flat, packed at `packing` times its nominal bulk
    /// density (1 for liquids).
    pub fn new(substance: Substance, fill_g: f64, packing: f64, mut rng: Rng) -> Content {
        let spec = *substance.spec();
        let density = spec.density_g_ml
            * if substance.is_granular() {
                packing
            } else {
                1.0
            };
        let (film_total_g, threshold) = match spec.flow {
            Flow::Liquid { film_g, .. } => (film_g * (fill_g / 150.0).powf(2.0 / 3.0), 0.0),
            Flow::Granular {
                repose_static_deg,
                repose_dynamic_deg,
                repose_jitter_deg,
                ..
            } => (
                0.0,
                draw_threshold(
                    &mut rng,
                    repose_static_deg,
                    repose_dynamic_deg,
                    repose_jitter_deg,
                ),
            ),
        };
        Content {
            substance,
            spec,
            density_g_mm3: density * 1e-3,
            fill_g,
            bulk_g: fill_g,
            film_g: 0.0,
            film_made_g: 0.0,
            film_total_g,
            out_g: 0.0,
            psi: 0.0,
            avalanching: false,
            threshold_deg: threshold,
            burst: 1.0,
            rng,
            outflow_g_s: 0.0,
            head_mm: 0.0,
        }
    }

    /// What the content is.
    pub fn substance(&self) -> Substance {
        self.substance
    }

    /// Grams still in the container (bulk and film).
    pub fn remaining_g(&self) -> f64 {
        self.bulk_g + self.film_g
    }

    /// Grams in the bulk.
    pub fn bulk_g(&self) -> f64 {
        self.bulk_g
    }

    /// Grams in the film on the wall.
    pub fn film_g(&self) -> f64 {
        self.film_g
    }

    /// Grams that have left over the lip so far.
    pub fn out_g(&self) -> f64 {
        self.out_g
    }

    /// Grams per second over the lip in the last step.
    pub fn outflow_g_s(&self) -> f64 {
        self.outflow_g_s
    }

    /// Head above the lip in the last step, mm.
    pub fn head_mm(&self) -> f64 {
        self.head_mm
    }

    /// Density used for volumes, g/ml.
    pub fn density_g_ml(&self) -> f64 {
        self.density_g_mm3 * 1e3
    }

    /// Bulk volume, mm³.
    pub fn volume_mm3(&self) -> f64 {
        self.bulk_g / self.density_g_mm3
    }

    /// The surface plane: orientation (rad) and level (mm) in the container frame.
    pub fn surface(&self, table: &VolumeTable) -> (f64, f64) {
        (self.psi, table.level(self.psi, self.volume_mm3()))
    }

    /// Share of the film still on the wall relative to a fully built film (0..1): how much an
    /// electrode that was wetted still sees.
    pub fn film_share(&self) -> f64 {
        if self.film_total_g > 0.0 {
            (self.film_g / self.film_total_g).clamp(0.0, 1.0)
        } else {
            0.0
        }
    }

    /// Advances by `dt` at container tilt `tilt` (rad) and returns the grams that left over
    /// the lip during the step.
    pub fn step(&mut self, dt: f64, tilt: f64, table: &VolumeTable) -> f64 {
        let r_lip = table.frustum().r_top;
        let mut out = match self.spec.flow {
            Flow::Liquid { viscosity_m2_s, .. } => {
                let tau = SLOSH_TAU_S + SLOSH_VISCOUS * viscosity_m2_s.sqrt();
                self.psi += (tilt - self.psi) * (1.0 - (-dt / tau).exp());
                let h = table.head(self.psi, self.volume_mm3());
                self.head_mm = h;
                let q = liquid_weir_mm3_s(h, r_lip, viscosity_m2_s * 1e6);
                q * self.density_g_mm3 * dt
            }
            Flow::Granular {
                repose_static_deg,
                repose_dynamic_deg,
                repose_jitter_deg,
                grain_mm,
                wall_friction_deg,
                slide_deg,
            } => {
                self.granular_surface(
                    dt,
                    tilt,
                    (repose_static_deg, repose_dynamic_deg, repose_jitter_deg),
                    (wall_friction_deg, slide_deg, table.frustum().taper().atan()),
                );
                let h = table.head(self.psi, self.volume_mm3());
                self.head_mm = h;
                let q = granular_weir_mm3_s(h, r_lip, grain_mm) * self.burst;
                q * self.density_g_mm3 * dt
            }
        };
        out = out.min(self.bulk_g).max(0.0);
        self.bulk_g -= out;
        self.out_g += out;
        self.outflow_g_s = out / dt;
        self.step_film(dt);
        out
    }

    fn granular_surface(
        &mut self,
        dt: f64,
        tilt: f64,
        (repose_static, repose_dynamic, jitter): (f64, f64, f64),
        (wall_friction_deg, slide_deg, taper): (f64, f64, f64),
    ) {
        // As the tilt grows the bed comes to rest on the pouring-side wall, and the angle it
        // holds tends from its own angles of repose to the lower wall friction angle.
        let w = wall_share(tilt);
        // Once that wall itself slopes down towards the lip steeply enough, the bed slides
        // out over it as a block.
        let wall = (tilt - std::f64::consts::FRAC_PI_2 + taper).to_degrees();
        let hold = 1.0 - ((wall - slide_deg) / SLIDE_RAMP_DEG).clamp(0.0, 1.0);
        let lower = |deg: f64| (deg + (wall_friction_deg - deg) * w).to_radians() * hold;
        let dynamic = lower(repose_dynamic);
        let slope = tilt - self.psi;
        if !self.avalanching && slope > lower(self.threshold_deg) {
            self.avalanching = true;
            // A burst's strength varies from one avalanche to the next.
            self.burst = (1.0 + 0.15 * self.rng.normal()).clamp(0.6, 1.4);
        }
        if self.avalanching {
            let goal = tilt - dynamic;
            self.psi += (goal - self.psi) * (1.0 - (-dt / AVALANCHE_TAU_S).exp());
            if tilt - self.psi <= dynamic + 0.1f64.to_radians() {
                self.avalanching = false;
                self.threshold_deg =
                    draw_threshold(&mut self.rng, repose_static, repose_dynamic, jitter);
            }
        } else if slope < -lower(self.threshold_deg) {
            // Tilted back beyond repose the other way: the bed slumps back.
            let goal = tilt + dynamic;
            self.psi += (goal - self.psi) * (1.0 - (-dt / AVALANCHE_TAU_S).exp());
        }
    }

    fn step_film(&mut self, dt: f64) {
        let Flow::Liquid {
            film_residual_g,
            film_drain_s,
            ..
        } = self.spec.flow
        else {
            return;
        };
        if self.film_total_g <= 0.0 {
            return;
        }
        // The wall the bulk has left keeps a film, in proportion to how much has left.
        let target = self.film_total_g * (self.out_g / (0.8 * self.fill_g)).min(1.0);
        if target > self.film_made_g {
            let d = (target - self.film_made_g).min(self.bulk_g);
            self.bulk_g -= d;
            self.film_g += d;
            self.film_made_g += d;
        }
        // It drains back into the bulk, down to a residual that stays.
        let residual = film_residual_g * (self.film_made_g / self.film_total_g);
        if self.film_g > residual {
            let d = (self.film_g - residual) * (1.0 - (-dt / film_drain_s).exp());
            self.film_g -= d;
            self.bulk_g += d;
        }
    }
}

/// Static angle for the next avalanche, deg.
fn draw_threshold(rng: &mut Rng, static_deg: f64, dynamic_deg: f64, jitter_deg: f64) -> f64 {
    let t = static_deg + jitter_deg * rng.normal();
    t.max(dynamic_deg + 0.3)
}

/// How much of a granular bed's weight rests on the pouring-side wall at `tilt` (0..1):
/// none up to 45 deg, all past 115 deg, linear between (a calibrated ramp: it makes rice and
/// lentils start to flow and finish at the tilts of the real pours).
pub fn wall_share(tilt: f64) -> f64 {
    ((tilt.to_degrees() - WALL_RAMP_DEG.0) / (WALL_RAMP_DEG.1 - WALL_RAMP_DEG.0)).clamp(0.0, 1.0)
}

/// Weir discharge of a liquid over a circular lip of radius `r` (mm) with head `h` (mm) and
/// kinematic viscosity `nu` (mm²/s), mm³/s.
pub fn liquid_weir_mm3_s(h: f64, r: f64, nu_mm2_s: f64) -> f64 {
    if h <= 0.0 {
        return 0.0;
    }
    let re = (G_MM_S2 * h).sqrt() * h / nu_mm2_s;
    let cd = WEIR_CD * re / (re + WEIR_RE_HALF);
    let inertial = cd * std::f64::consts::FRAC_PI_2 * (G_MM_S2 * r).sqrt() * h * h;
    let chord = 2.0 * (2.0 * r * h).sqrt();
    let viscous = G_MM_S2 * chord * h * h * h / (3.0 * nu_mm2_s);
    1.0 / (1.0 / inertial + 1.0 / viscous)
}

/// Granular discharge over a circular lip of radius `r` (mm) with head `h` (mm) for grains of
/// size `d` (mm), mm³/s of bulk.
pub fn granular_weir_mm3_s(h: f64, r: f64, d: f64) -> f64 {
    let e = h - BEVERLOO_K * d;
    if e <= 0.0 {
        return 0.0;
    }
    GRANULAR_CD * std::f64::consts::FRAC_PI_2 * (G_MM_S2 * r).sqrt() * e * e
}

/// Packets of substance between the lip and the receiving cup.
#[derive(Debug, Clone, Default)]
pub struct Flight {
    /// (landing time, grams, impact speed mm/s), in order of landing.
    packets: VecDeque<(f64, f64, f64)>,
    in_flight_g: f64,
}

/// Packets closer in landing time than this are merged, s.
const MERGE_S: f64 = 0.002;

impl Flight {
    /// Nothing in flight.
    pub fn new() -> Flight {
        Flight {
            packets: VecDeque::with_capacity(512),
            in_flight_g: 0.0,
        }
    }

    /// Grams in the air.
    pub fn in_flight_g(&self) -> f64 {
        self.in_flight_g
    }

    /// Sends `grams` off at `t` to land after a fall of `drop_mm` with initial downward speed
    /// `v0_mm_s`.
    pub fn launch(&mut self, t: f64, grams: f64, drop_mm: f64, v0_mm_s: f64) {
        if grams <= 0.0 {
            return;
        }
        let drop = drop_mm.max(1.0);
        let v_land = (v0_mm_s * v0_mm_s + 2.0 * G_MM_S2 * drop).sqrt();
        let flight = (v_land - v0_mm_s) / G_MM_S2;
        // Landings stay in order: a stream does not overtake itself.
        let mut land = t + flight;
        if let Some(back) = self.packets.back_mut() {
            if land <= back.0 {
                land = back.0;
            }
            if land - back.0 < MERGE_S {
                let m = back.1 + grams;
                back.2 = (back.2 * back.1 + v_land * grams) / m;
                back.1 = m;
                self.in_flight_g += grams;
                return;
            }
        }
        self.packets.push_back((land, grams, v_land));
        self.in_flight_g += grams;
    }

    /// Lands everything due by `t`: returns (grams, momentum in g mm/s).
    pub fn land(&mut self, t: f64) -> (f64, f64) {
        let mut grams = 0.0;
        let mut momentum = 0.0;
        while let Some(&(when, g, v)) = self.packets.front() {
            if when > t {
                break;
            }
            self.packets.pop_front();
            grams += g;
            momentum += g * v;
        }
        self.in_flight_g = (self.in_flight_g - grams).max(0.0);
        if self.packets.is_empty() {
            self.in_flight_g = 0.0;
        }
        (grams, momentum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::geometry::Frustum;

    fn table() -> VolumeTable {
        VolumeTable::new(Frustum {
            r_bottom: 28.4,
            r_top: 31.9,
            height: 111.4,
        })
    }

    #[test]
    fn weir_rises_with_head_and_viscosity_slows_it() {
        let water = liquid_weir_mm3_s(10.0, 32.0, 1.0);
        let oil = liquid_weir_mm3_s(10.0, 32.0, 60.0);
        let honey = liquid_weir_mm3_s(10.0, 32.0, 4000.0);
        assert!(water > oil && oil > honey * 5.0, "{water} {oil} {honey}");
        assert!(liquid_weir_mm3_s(5.0, 32.0, 1.0) < water);
        assert_eq!(liquid_weir_mm3_s(0.0, 32.0, 1.0), 0.0);
        assert_eq!(granular_weir_mm3_s(2.0, 32.0, 2.5), 0.0);
        assert!(granular_weir_mm3_s(10.0, 32.0, 2.5) > granular_weir_mm3_s(10.0, 32.0, 5.0));
    }

    #[test]
    fn nothing_flows_below_the_lip_angle() {
        let t = table();
        for s in Substance::ALL {
            let mut c = Content::new(s, 150.0, 1.0, Rng::seed_from_u64(1));
            for _ in 0..2000 {
                let out = c.step(0.002, 20f64.to_radians(), &t);
                assert_eq!(out, 0.0, "{s}");
            }
        }
    }

    #[test]
    fn flight_conserves_mass_and_keeps_order() {
        let mut f = Flight::new();
        let mut sent = 0.0;
        let mut landed = 0.0;
        for i in 0..1000 {
            let t = i as f64 * 0.001;
            f.launch(t, 0.05, 100.0 + (i % 7) as f64, 300.0);
            sent += 0.05;
            landed += f.land(t).0;
            assert!((sent - landed - f.in_flight_g()).abs() < 1e-9);
        }
        landed += f.land(10.0).0;
        assert!((sent - landed).abs() < 1e-9 && f.in_flight_g() == 0.0);
    }
}
