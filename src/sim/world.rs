//! The simulated world stepped in virtual time: an arm's wrist tilting a container held in
//! the sensing gripper, the content inside, the stream, the receiving cup on its scale, and
//! the two sensing boards. This is the API the virtual rig and the closed-loop evaluators
//! drive; the dataset runners in `pour.rs` and `grasp.rs` use nothing else.
//!
//! Everything random is drawn from streams forked off `WorldConfig::seed` (and, for the
//! day-to-day variation of the boards, off `day`), one stream per part, so the same
//! configuration and the same calls give the same numbers, and drawing more in one part does
//! not shift another.

use super::electrodes::{
    self, added_pf, conductor_share, direct_pf, Boards, Facing, Media, ELECTRODE_HEIGHT_MM,
    ELECTRODE_PITCH_MM, ELECTRODE_WIDTH_MM, JAW_ORDER, PER_JAW,
};
use super::flow::{Content, Flight, G_MM_S2};
use super::geometry::{Frustum, VolumeTable};
use super::gripper::{conformity, contact_mm, Gripper};
pub use super::materials::{Container, Substance};
use super::materials::{ContainerSpec, Flow};
use super::scale::{impact_g, Scale, ScaleConfig};
use crate::rng::Rng;

/// How far past an electrode's edges the content is sensed: (reach in mm, weight) of nested
/// bands whose wetted shares add up to the electrode's (weights sum to 1).
pub const FRINGE_BANDS: [(f64, f64); 2] = [(0.0, 0.7), (2.0, 0.3)];
/// Content lying on the bottom next to a jaw's wall counts for that jaw's electrodes as up to
/// these shares of a wetted electrode, falling off with the electrode's height above the bottom
/// over [`BOTTOM_RANGE_MM`] and with the content's distance from the wall over
/// [`BOTTOM_REACH_MM`]: the real bottom electrode of the second jaw (e5) keeps some counts
/// while the content still lies on the bottom next to it, and loses them as it recedes:
/// about 6 % of its full change for water and vinegar, about 20 % for oil, rice and lentils
/// (a dielectric's field spreads further than a conductor's, which ends on its surface).
pub const BOTTOM_SHARE_CONDUCTOR: f64 = 0.25;
/// The share for a dielectric content (see [`BOTTOM_SHARE_CONDUCTOR`]); between the two, the
/// share follows the content's conductor share.
pub const BOTTOM_SHARE_DIELECTRIC: f64 = 0.75;
/// Height above the bottom over which the bottom content's share falls off by `1/e`, mm.
pub const BOTTOM_RANGE_MM: f64 = 10.0;
/// Distance from the wall over which the bottom content's share falls off by `1/e`, mm.
pub const BOTTOM_REACH_MM: f64 = 8.0;
/// Longest internal step, s: the scale's 12 Hz oscillator and the avalanches need it.
pub const MAX_SUBSTEP_S: f64 = 0.002;
/// Share of a fully wetted electrode's dielectric response a fresh film as heavy as oil's
/// gives (the real oil pours' jaw-2 electrodes keep a few counts for about a second after the
/// oil has left them, and 1-2 counts at the end).
pub const FILM_RESPONSE: f64 = 0.15;
/// The film mass of oil in the material table, g: films scale from it.
const OIL_FILM_G: f64 = 17.0;
/// Receiving cup's inner cross-section, mm² (90 mm diameter).
pub const RECEIVER_AREA_MM2: f64 = 6362.0;
/// Receiving cup and scale pan as a conducting body reached through the stream, pF: with
/// nothing in the cup, and added by 150 ml of conducting liquid in it.
pub const RECEIVER_EMPTY_PF: f64 = 30.0;
/// Added by 150 ml of conducting liquid in the receiving cup, pF (growing with the cube root
/// of the volume poured).
pub const RECEIVER_FULL_PF: f64 = 6.0;
/// Outflow above which the stream is continuous (an electrical path to the cup), g/s.
pub const STREAM_CONTINUOUS_G_S: f64 = 4.0;

/// Everything that defines a world. [`Default`]: the PP cup of the real pours with 150 g of
/// water, day 0, seed 0, held in a closed grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldConfig {
    /// The container gripped.
    pub container: Container,
    /// What is in it.
    pub substance: Substance,
    /// Grams in the container.
    pub fill_g: f64,
    /// Recording day: the boards' offsets and gain are a function of it.
    pub day: u32,
    /// Seed of everything else.
    pub seed: u64,
    /// Trial of the day (the boards drift slowly over a day).
    pub iteration: u32,
    /// Height of the middle electrodes' centre above the container's outer bottom, mm
    /// (`None`: the container's nominal grasp height).
    pub grasp_height_mm: Option<f64>,
    /// Container centre off the gripper's axis along the jaws (towards jaw 1), mm. Matters
    /// only for a grasp from the table.
    pub grasp_offset_mm: f64,
    /// Gripper opening at the start, mm: `None` holds the container in a closed grasp;
    /// `Some(o)` starts open with the container standing on the table between the jaws.
    pub initial_opening_mm: Option<f64>,
    /// Packing of a granular fill relative to its nominal bulk density (1 = nominal).
    pub packing: f64,
    /// Depth of the receiving cup's bottom below the wrist axis, mm.
    pub receiver_drop_mm: f64,
    /// The scale.
    pub scale: ScaleConfig,
}

impl Default for WorldConfig {
    fn default() -> Self {
        WorldConfig {
            container: Container::Pp,
            substance: Substance::Water,
            fill_g: 150.0,
            day: 0,
            seed: 0,
            iteration: 0,
            grasp_height_mm: None,
            grasp_offset_mm: 0.0,
            initial_opening_mm: None,
            packing: 1.0,
            receiver_drop_mm: 150.0,
            scale: ScaleConfig::default(),
        }
    }
}

impl WorldConfig {
    /// Inner shape of the container.
    pub fn frustum(&self) -> Frustum {
        inner_frustum(self.container.spec())
    }

    /// Grasp height in effect, mm.
    pub fn grasp_height(&self) -> f64 {
        self.grasp_height_mm
            .unwrap_or(self.container.spec().grasp_height_mm)
    }

    /// Grams of the substance that fill the container to its rim at this packing.
    pub fn capacity_g(&self) -> f64 {
        let packing = if self.substance.is_granular() {
            self.packing
        } else {
            1.0
        };
        self.frustum().capacity() * 1e-3 * self.substance.spec().density_g_ml * packing
    }

    /// Checks the configuration; the error names the field.
    pub fn validate(&self) -> Result<(), WorldConfigError> {
        use WorldConfigError::*;
        if !(self.fill_g.is_finite() && self.fill_g >= 0.0) {
            return Err(FillNotFinite(self.fill_g));
        }
        let cap = self.capacity_g();
        if self.fill_g > 0.9 * cap {
            return Err(Overfilled {
                fill_g: self.fill_g,
                container: self.container,
                substance: self.substance,
                capacity_g: cap,
            });
        }
        if !(self.packing > 0.5 && self.packing < 1.5) {
            return Err(Packing(self.packing));
        }
        let h = self.grasp_height();
        let spec = self.container.spec();
        if !(h.is_finite() && h > 0.0 && h < spec.height_mm) {
            return Err(GraspHeight {
                height_mm: h,
                container_mm: spec.height_mm,
            });
        }
        if let Some(o) = self.initial_opening_mm {
            if !(o.is_finite() && (0.0..=super::gripper::MAX_OPENING_MM).contains(&o)) {
                return Err(InitialOpening(o));
            }
        }
        if !self.grasp_offset_mm.is_finite() || self.grasp_offset_mm.abs() > 20.0 {
            return Err(GraspOffset(self.grasp_offset_mm));
        }
        if self.receiver_drop_mm.is_nan() || self.receiver_drop_mm <= 0.0 {
            return Err(ReceiverDrop(self.receiver_drop_mm));
        }
        Ok(())
    }
}

/// What is wrong with a [`WorldConfig`]; every message names the field.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum WorldConfigError {
    /// `fill_g` is negative or not finite.
    #[error("fill_g = {0} must be finite and >= 0")]
    FillNotFinite(f64),
    /// More than 90 % of what the container holds of the substance.
    #[error(
        "fill_g = {fill_g} g is more than 90 % of what the {container} container holds of {substance} ({capacity_g:.0} g)"
    )]
    Overfilled {
        /// The fill asked for.
        fill_g: f64,
        /// The container.
        container: Container,
        /// The substance.
        substance: Substance,
        /// What the container holds of it at this packing, to the rim.
        capacity_g: f64,
    },
    /// `packing` outside `0.5..1.5`.
    #[error("packing = {0} must lie in 0.5..1.5")]
    Packing(f64),
    /// The grasp height (given or the container's) is not within the container.
    #[error("grasp height {height_mm} mm must lie within the container (0..{container_mm} mm)")]
    GraspHeight {
        /// The grasp height in effect.
        height_mm: f64,
        /// The container's height.
        container_mm: f64,
    },
    /// `initial_opening_mm` beyond the gripper's stroke.
    #[error("initial_opening_mm = {0} must lie in 0..90")]
    InitialOpening(f64),
    /// `grasp_offset_mm` outside `-20..20`.
    #[error("grasp_offset_mm = {0} must lie in -20..20")]
    GraspOffset(f64),
    /// `receiver_drop_mm` not positive.
    #[error("receiver_drop_mm = {0} must be positive")]
    ReceiverDrop(f64),
}

/// Inner frustum of a container.
pub fn inner_frustum(spec: &ContainerSpec) -> Frustum {
    Frustum {
        r_bottom: spec.r_bottom_mm - spec.wall_mm,
        r_top: spec.r_top_mm - spec.wall_mm,
        height: spec.height_mm - spec.wall_mm,
    }
}

/// The simulated world.
#[derive(Debug, Clone)]
pub struct World {
    cfg: WorldConfig,
    spec: ContainerSpec,
    frustum: Frustum,
    table: &'static VolumeTable,
    t: f64,
    angle: f64,
    omega: f64,
    gripper: Gripper,
    content: Content,
    flight: Flight,
    poured_g: f64,
    landing_g_s: f64,
    scale: Scale,
    boards: Boards,
    media: Media,
    /// Outer heights of each electrode's lower and upper edge, by electrode index.
    bands: [(f64, f64); 10],
    /// Widest outer radius facing the jaws.
    contact_radius: f64,
    /// Film each electrode still sees, as a share of a full film (1 right after the content
    /// left it, draining with the substance's film time constant).
    film_seen: [f64; 10],
    /// Time of the last film update.
    film_t: f64,
}

impl World {
    /// A world as configured: upright, at rest, wrist at 0; the container held in a closed
    /// grasp unless `initial_opening_mm` is set.
    ///
    /// # Panics
    /// When the configuration is invalid (see [`WorldConfig::validate`], or use
    /// [`World::try_new`]).
    pub fn new(cfg: WorldConfig) -> World {
        match World::try_new(cfg) {
            Ok(w) => w,
            Err(e) => panic!("invalid WorldConfig: {e}"),
        }
    }

    /// [`World::new`] returning the configuration's problem instead of panicking.
    pub fn try_new(cfg: WorldConfig) -> Result<World, WorldConfigError> {
        cfg.validate()?;
        let spec = *cfg.container.spec();
        let frustum = inner_frustum(&spec);
        let table = VolumeTable::cached(cfg.container.index(), frustum);
        let mut rng = Rng::seed_from_u64(cfg.seed);
        let content_rng = rng.fork(1);
        let scale_rng = rng.fork(2);
        let mut board_rng = rng.fork(3);
        let z_mid = cfg.grasp_height();
        let mut bands = [(0.0, 0.0); 10];
        for order in &JAW_ORDER {
            for (p, &e) in order.iter().enumerate() {
                let zc = z_mid + (p as f64 - 2.0) * ELECTRODE_PITCH_MM;
                bands[e] = (
                    zc - 0.5 * ELECTRODE_HEIGHT_MM,
                    zc + 0.5 * ELECTRODE_HEIGHT_MM,
                );
            }
        }
        let top_of_pads = (z_mid + 2.0 * ELECTRODE_PITCH_MM + 0.5 * ELECTRODE_HEIGHT_MM)
            .clamp(0.0, spec.height_mm);
        let contact_radius = outer_radius(&spec, top_of_pads);
        let gripper = match cfg.initial_opening_mm {
            None => Gripper::closed(contact_radius, spec.stiffness_n_per_mm),
            Some(o) => Gripper::new(
                o,
                contact_radius,
                cfg.grasp_offset_mm,
                spec.stiffness_n_per_mm,
                true,
            ),
        };
        let sub = cfg.substance.spec();
        let content_eps = if cfg.substance.is_granular() {
            1.0 + (sub.permittivity - 1.0) * cfg.packing
        } else {
            sub.permittivity
        };
        let media = Media {
            wall_mm: spec.wall_mm,
            wall_eps: spec.permittivity,
            content_eps,
            eta: if cfg.substance.is_granular() {
                0.0
            } else {
                conductor_share(sub.permittivity, sub.conductivity_s_m)
            },
        };
        Ok(World {
            content: Content::new(cfg.substance, cfg.fill_g, cfg.packing, content_rng),
            scale: Scale::new(cfg.scale, scale_rng),
            boards: Boards::new(cfg.day, cfg.iteration, &mut board_rng),
            spec,
            frustum,
            table,
            t: 0.0,
            angle: 0.0,
            omega: 0.0,
            gripper,
            flight: Flight::new(),
            poured_g: 0.0,
            landing_g_s: 0.0,
            media,
            bands,
            contact_radius,
            film_seen: [0.0; 10],
            film_t: 0.0,
            cfg,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    /// Advances the physics by `dt_s` (internally in steps of at most 2 ms).
    pub fn step(&mut self, dt_s: f64) {
        if dt_s.is_nan() || dt_s <= 0.0 {
            return;
        }
        let n = (dt_s / MAX_SUBSTEP_S).ceil().max(1.0) as usize;
        let h = dt_s / n as f64;
        for _ in 0..n {
            self.substep(h);
        }
    }

    fn substep(&mut self, h: f64) {
        self.angle = (self.angle + self.omega * h).clamp(0.0, std::f64::consts::PI);
        self.gripper.step(h);
        let out = self.content.step(h, self.angle, self.table);
        if out > 0.0 {
            let v0 = (G_MM_S2 * self.content.head_mm()).sqrt();
            self.flight.launch(self.t, out, self.drop_mm(), v0);
        }
        let t1 = self.t + h;
        let (landed, momentum) = self.flight.land(t1);
        self.poured_g += landed;
        // Landing rate smoothed over 50 ms (packets land in 2 ms bunches).
        self.landing_g_s += (landed / h - self.landing_g_s) * (1.0 - (-h / 0.05).exp());
        self.scale
            .step(self.t, h, self.poured_g, impact_g(momentum, h));
        self.t = t1;
    }

    /// Height of the lip above the receiving surface, mm.
    fn drop_mm(&self) -> f64 {
        let (s, c) = self.angle.sin_cos();
        let lip = (self.spec.height_mm - self.cfg.grasp_height()) * c - self.spec.r_top_mm * s;
        let density = self.content.density_g_ml() * 1e-3;
        let surface = -self.cfg.receiver_drop_mm + self.poured_g / density / RECEIVER_AREA_MM2;
        lip - surface
    }

    /// Virtual time, s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// Commands the wrist (joint 7) tilt velocity, rad/s; positive tips the container
    /// towards jaw 1 and its lip. The tilt stays within 0..pi.
    pub fn set_wrist_velocity(&mut self, rad_per_s: f64) {
        self.omega = if rad_per_s.is_finite() {
            rad_per_s
        } else {
            0.0
        };
    }

    /// Wrist tilt, rad (0 = upright).
    pub fn wrist_angle_rad(&self) -> f64 {
        self.angle
    }

    /// Commands the gripper opening, mm (0 = closed on nothing .. 90 = open).
    pub fn set_gripper_target(&mut self, opening_mm: f64) {
        self.gripper.set_target(opening_mm);
    }

    /// Gripper opening, mm.
    pub fn gripper_opening_mm(&self) -> f64 {
        self.gripper.opening_mm()
    }

    /// Grip force, N.
    pub fn grip_force_n(&self) -> f64 {
        self.gripper.force_n()
    }

    /// Capacitance each electrode adds over its stray value now, pF, without noise.
    pub fn electrode_capacitance_pf(&self) -> [f64; 10] {
        let (psi, level) = self.content.surface(self.table);
        let wall = self.spec.wall_mm;
        let mut facing = [Facing {
            gap_mm: 0.0,
            contact_mm: 0.0,
            wall_share: 0.0,
            wetted: 0.0,
            film: 0.0,
            depth_dielectric: 1.0,
            depth_conductor: 1.0,
        }; 10];
        let mut cpp = [0.0; 10];
        let film_share = self.film_strength();
        let has_content = self.content.bulk_g() > 1e-9;
        for (jaw, order) in JAW_ORDER.iter().enumerate() {
            let contact = self.gripper.contact(jaw);
            let side = if jaw == 0 { 1.0 } else { -1.0 };
            let squeeze = 1.0 - conformity(contact.force_n);
            let layer = contact_mm(contact.force_n);
            for &e in order.iter().take(PER_JAW) {
                let (lo, hi) = self.bands[e];
                let zc = 0.5 * (lo + hi);
                let taper = (self.contact_radius - outer_radius(&self.spec, zc)).max(0.0);
                let gap = contact.gap_mm + taper * squeeze;
                let wall_share =
                    ((hi.min(self.spec.height_mm) - lo.max(0.0)) / (hi - lo)).clamp(0.0, 1.0);
                let wetted = if has_content {
                    let r = outer_radius(&self.spec, zc);
                    let half = 0.5 * ELECTRODE_WIDTH_MM / r;
                    // The fringing field reaches past the copper's edges: nested bands.
                    FRINGE_BANDS
                        .iter()
                        .map(|&(reach, weight)| {
                            weight
                                * self.frustum.wetted_fraction(
                                    psi,
                                    level,
                                    side,
                                    lo - wall - reach,
                                    hi - wall + reach,
                                    half,
                                )
                        })
                        .sum::<f64>()
                } else {
                    0.0
                };
                // Content on the bottom near this jaw's wall, seen by the lowest electrodes.
                let share = BOTTOM_SHARE_DIELECTRIC
                    + (BOTTOM_SHARE_CONDUCTOR - BOTTOM_SHARE_DIELECTRIC) * self.media.eta;
                let near = (-(lo - wall).max(0.0) / BOTTOM_RANGE_MM).exp() * share;
                let wetted = if has_content && near > 1e-4 {
                    let bottom = bottom_strip_share(&self.frustum, psi, level, side);
                    wetted + (1.0 - wetted) * near * bottom
                } else {
                    wetted
                };
                // How deep the content behind the electrode is, across its height.
                let (mut dd, mut dc, mut n) = (0.0, 0.0, 0.0);
                if has_content {
                    for f in [0.2, 0.5, 0.8] {
                        let z = lo - wall + f * (hi - lo);
                        let d = self.frustum.depth_behind_wall(psi, level, side, z);
                        if d > 0.0 {
                            dd += 1.0 - (-d / electrodes::RANGE_MM).exp();
                            dc += 1.0 - (-d / electrodes::CONDUCTOR_DEPTH_MM).exp();
                            n += 1.0;
                        }
                    }
                }
                let (depth_dielectric, depth_conductor) = if n > 0.0 {
                    (dd / n, dc / n)
                } else {
                    (1.0, 1.0)
                };
                facing[e] = Facing {
                    gap_mm: gap,
                    contact_mm: layer,
                    wall_share,
                    wetted,
                    film: self.film_seen[e] * film_share,
                    depth_dielectric,
                    depth_conductor,
                };
                cpp[e] = direct_pf(gap, layer, &self.media) * wall_share;
            }
        }
        let mut out = [0.0; 10];
        if self.media.eta > 0.0 {
            let couple = |e: usize| facing[e].wetted * facing[e].depth_conductor * cpp[e];
            let total: f64 = (0..10).map(couple).sum();
            let volume_ml = self.content.volume_mm3() * 1e-3;
            let mut body = electrodes::BODY_SELF_PF * (volume_ml / 150.0).max(0.0).cbrt();
            // Through the bottom to the palm below it, while the bottom is wet and faces down.
            body += electrodes::BOTTOM_BODY_PF
                * bottom_wet_share(&self.frustum, psi, level)
                * self.angle.cos().max(0.0);
            body += self.stream_pf();
            for e in 0..10 {
                let others = total - couple(e);
                let ground = body + electrodes::OTHERS_TO_GROUND * others;
                out[e] = added_pf(&facing[e], &self.media, ground);
            }
        } else {
            for e in 0..10 {
                out[e] = added_pf(&facing[e], &self.media, 0.0);
            }
        }
        out
    }

    /// Share of a wetted electrode's dielectric response a fresh film gives: [`FILM_RESPONSE`]
    /// for a film as heavy as oil's, less for lighter films, none for granular media.
    fn film_strength(&self) -> f64 {
        match self.cfg.substance.spec().flow {
            Flow::Liquid { film_g, .. } => FILM_RESPONSE * (film_g / OIL_FILM_G).min(1.0),
            Flow::Granular { .. } => 0.0,
        }
    }

    /// Drain time constant of the film an electrode sees (s), and the share that never drains
    /// (none: the residual film of the material table collects at the rim, not behind the
    /// electrodes; the real oil pours end within a count of the empty cup).
    fn film_decay(&self) -> (f64, f64) {
        match self.cfg.substance.spec().flow {
            Flow::Liquid { film_drain_s, .. } => (film_drain_s, 0.0),
            Flow::Granular { .. } => (1.0, 0.0),
        }
    }

    /// What a continuous conducting stream adds to the content's capacitance to ground, pF:
    /// the receiving cup behind the stream's resistance (first-order roll-off at the sensor's
    /// frequency).
    fn stream_pf(&self) -> f64 {
        let sub = self.cfg.substance.spec();
        let rate = self.content.outflow_g_s().min(self.landing_g_s.max(0.0));
        if self.media.eta <= 0.0 || rate < STREAM_CONTINUOUS_G_S || self.flight.in_flight_g() <= 0.0
        {
            return 0.0;
        }
        let c_rx = RECEIVER_EMPTY_PF
            + RECEIVER_FULL_PF * (self.poured_g / (150.0 * sub.density_g_ml)).max(0.0).cbrt();
        // R = L rho v / (sigma mdot) for a stream of length L falling at about v.
        let length_m = (self.drop_mm() * 1e-3).max(0.02);
        let rho = sub.density_g_ml * 1e3;
        let mdot = rate * 1e-3;
        let resistance = length_m * rho * 1.5 / (sub.conductivity_s_m * mdot);
        let x = electrodes::SENSOR_OMEGA * resistance * c_rx * 1e-12;
        c_rx / (1.0 + x * x).sqrt()
    }

    /// One touchRead sample of all ten electrodes now (noise drawn here): e0-e4 jaw 1,
    /// e5-e9 jaw 2.
    pub fn sample_counts(&mut self) -> [u16; 10] {
        let pf = self.electrode_capacitance_pf();
        // Remember how wet each electrode has been, for the film it keeps seeing.
        let wetted = self.wetted_now();
        // A film left where the content was drains away from the moment the wall dries.
        let (tau, floor) = self.film_decay();
        let decay = (-(self.t - self.film_t).max(0.0) / tau).exp();
        self.film_t = self.t;
        for (seen, w) in self.film_seen.iter_mut().zip(wetted) {
            let drained = floor + (*seen - floor).max(0.0) * decay;
            *seen = drained.min(*seen).max(w);
        }
        self.boards.sample(self.t, &pf)
    }

    /// Wetted share of each electrode now (0..1).
    pub fn wetted_now(&self) -> [f64; 10] {
        let mut out = [0.0; 10];
        if self.content.bulk_g() <= 1e-9 {
            return out;
        }
        let (psi, level) = self.content.surface(self.table);
        let wall = self.spec.wall_mm;
        for (jaw, order) in JAW_ORDER.iter().enumerate() {
            let side = if jaw == 0 { 1.0 } else { -1.0 };
            for &e in order {
                let (lo, hi) = self.bands[e];
                let r = outer_radius(&self.spec, 0.5 * (lo + hi));
                out[e] = self.frustum.wetted_fraction(
                    psi,
                    level,
                    side,
                    lo - wall,
                    hi - wall,
                    0.5 * ELECTRODE_WIDTH_MM / r,
                );
            }
        }
        out
    }

    /// What the scale would print now, g (its last 10 Hz reading: noise, impact, drift).
    pub fn scale_reading_g(&mut self) -> f64 {
        self.scale.reading_g()
    }

    /// When the scale's last reading completed, s.
    pub fn scale_reading_time_s(&self) -> f64 {
        self.scale.reading_t()
    }

    /// Grams in the receiving cup (ground truth).
    pub fn poured_g(&self) -> f64 {
        self.poured_g
    }

    /// Grams between the lip and the cup.
    pub fn in_flight_g(&self) -> f64 {
        self.flight.in_flight_g()
    }

    /// Grams still in the container (bulk and film).
    pub fn remaining_g(&self) -> f64 {
        self.content.remaining_g()
    }

    /// Grams per second leaving over the lip (last internal step).
    pub fn outflow_g_s(&self) -> f64 {
        self.content.outflow_g_s()
    }

    /// Height of the content's surface above the lip, mm (0 while below it).
    pub fn head_mm(&self) -> f64 {
        self.content.head_mm()
    }

    /// The content's state.
    pub fn content(&self) -> &Content {
        &self.content
    }

    /// The smallest tilt at which content of this volume (at rest, level) reaches the lip,
    /// rad: below it nothing can flow.
    pub fn lip_angle_rad(&self) -> f64 {
        let v = self.content.volume_mm3();
        let mut lo = 0.0f64;
        let mut hi = std::f64::consts::PI;
        for _ in 0..50 {
            let mid = 0.5 * (lo + hi);
            if self.table.lip_volume(mid) > v {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo
    }
}

/// Share (0..1) of the container's inner bottom under the content plane (`psi`, `level`).
pub fn bottom_wet_share(f: &Frustum, psi: f64, level: f64) -> f64 {
    let s = psi.sin();
    let r = f.r_bottom;
    if s.abs() < 1e-9 {
        return if level >= 0.0 { 1.0 } else { 0.0 };
    }
    // At z = 0 the content is where x >= -level / sin(psi).
    super::geometry::segment_area(-level / s, r) / (std::f64::consts::PI * r * r)
}

/// Weighted share (0..1) of the inner bottom next to the wall on `side` that lies under the
/// content plane (`psi`, `level`): content at distance `d` from the wall weighs
/// `exp(-d / BOTTOM_REACH_MM)`.
pub fn bottom_strip_share(f: &Frustum, psi: f64, level: f64, side: f64) -> f64 {
    let s = psi.sin();
    let r = f.r_bottom;
    // On the bottom (z = 0) at x = side (r - d): covered iff -side (r - d) sin(psi) <= level.
    if s.abs() < 1e-9 {
        return if level >= 0.0 { 1.0 } else { 0.0 };
    }
    if side > 0.0 {
        // Covered: d <= r + level / s.
        let d1 = (r + level / s).max(0.0);
        1.0 - (-d1 / BOTTOM_REACH_MM).exp()
    } else {
        // Covered: d >= r - level / s.
        let d0 = (r - level / s).max(0.0);
        (-d0 / BOTTOM_REACH_MM).exp()
    }
}

/// Outer radius of a container at outer height `z`, mm.
pub fn outer_radius(spec: &ContainerSpec, z: f64) -> f64 {
    let z = z.clamp(0.0, spec.height_mm);
    spec.r_bottom_mm + (spec.r_top_mm - spec.r_bottom_mm) * z / spec.height_mm
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_world_is_the_real_setup_at_rest() {
        let mut w = World::new(WorldConfig::default());
        assert_eq!(w.time_s(), 0.0);
        assert_eq!(w.wrist_angle_rad(), 0.0);
        assert!((w.remaining_g() - 150.0).abs() < 1e-12);
        w.step(1.0);
        assert!((w.time_s() - 1.0).abs() < 1e-12);
        assert_eq!(w.poured_g(), 0.0);
        let c = w.sample_counts();
        // Water behind the lower electrodes of both jaws: e4, e1 and e5, e6 well above stray.
        for e in [4, 1, 5, 6] {
            assert!(
                f64::from(c[e]) > electrodes::STRAY_COUNTS[e] + 100.0,
                "e{e}: {c:?}"
            );
        }
        for e in [0, 3, 8, 9] {
            assert!(
                f64::from(c[e]) < electrodes::STRAY_COUNTS[e] + 20.0,
                "e{e}: {c:?}"
            );
        }
    }

    #[test]
    fn invalid_configs_are_refused() {
        let over = WorldConfig {
            fill_g: 1000.0,
            ..WorldConfig::default()
        };
        assert!(matches!(
            World::try_new(over).unwrap_err(),
            WorldConfigError::Overfilled { .. }
        ));
        let nan = WorldConfig {
            fill_g: f64::NAN,
            ..WorldConfig::default()
        };
        assert!(World::try_new(nan).is_err());
    }
}
