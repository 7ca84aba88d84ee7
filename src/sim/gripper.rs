//! The parallel gripper: jaw travel, contact with the container and spring compliance.
//!
//! Along the jaw axis `x` (jaw 1 at `+opening/2`, jaw 2 at `-opening/2`), the container's
//! outer surface spans `x_c ± R` where `R` is its widest outer radius over the electrodes'
//! span (parallel jaws touch a tapered cup there first). The motor drives the opening towards
//! its target at 45 mm/s (90 mm in 2 s), slowing as the grip force approaches its limit, and
//! stalls there. Once a jaw touches, the force is the compression of the two pads and the
//! container's wall in series. A container standing on the table slides when only one jaw
//! pushes it, so a grasp off-centre touches one jaw first, pushes, then squeezes.
//!
//! Force also shapes what the electrodes see: the soft pads close the gap left by a taper
//! (`conformity`) and squeeze out the air film of the contact (`contact_mm`).

/// Closing speed, mm/s (the gripper closes 90 mm in 2 s).
pub const SPEED_MM_S: f64 = 45.0;
/// Full opening, mm.
pub const MAX_OPENING_MM: f64 = 90.0;
/// Grip force limit, N.
pub const FORCE_LIMIT_N: f64 = 10.0;
/// Stiffness of one jaw's pad, N/mm.
pub const PAD_STIFFNESS_N_MM: f64 = 8.0;
/// Force with which a container sliding on the table resists being pushed, N.
pub const PUSH_FORCE_N: f64 = 0.4;
/// Contact layer with no force and its floor under full force, mm.
pub const CONTACT_FREE_MM: f64 = 0.5;
/// The contact layer's floor under full force, mm: it thins from [`CONTACT_FREE_MM`] towards
/// this as the grip force grows.
pub const CONTACT_MIN_MM: f64 = 0.03;
/// Force scale of the contact layer's squeezing, N.
pub const CONTACT_FORCE_N: f64 = 1.5;

/// Gripper and container state along the jaw axis.
#[derive(Debug, Clone, PartialEq)]
pub struct Gripper {
    opening_mm: f64,
    target_mm: f64,
    /// Centre of the container relative to the gripper's centre, mm.
    center_mm: f64,
    /// The container's widest outer radius facing the jaws, mm.
    radius_mm: f64,
    /// Series stiffness of two pads and the wall, N/mm.
    stiffness_n_mm: f64,
    /// Whether the container stands on a table (slides when pushed) or hangs in the grasp.
    on_table: bool,
    force_n: f64,
}

/// What one jaw sees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JawContact {
    /// Gap between the jaw face and the container, mm (0 in contact).
    pub gap_mm: f64,
    /// Force pressing the jaw on the container, N.
    pub force_n: f64,
}

impl Gripper {
    /// A gripper at `opening_mm` with a container of widest outer radius `radius_mm`, centred
    /// `center_mm` off the gripper's axis, whose wall has diametral stiffness `wall_n_mm`.
    pub fn new(
        opening_mm: f64,
        radius_mm: f64,
        center_mm: f64,
        wall_n_mm: f64,
        on_table: bool,
    ) -> Gripper {
        let stiffness_n_mm = 1.0 / (2.0 / PAD_STIFFNESS_N_MM + 1.0 / wall_n_mm);
        let mut g = Gripper {
            opening_mm: opening_mm.clamp(0.0, MAX_OPENING_MM),
            target_mm: opening_mm.clamp(0.0, MAX_OPENING_MM),
            center_mm,
            radius_mm,
            stiffness_n_mm,
            on_table,
            force_n: 0.0,
        };
        g.settle_contacts();
        g
    }

    /// A closed grasp at the force limit, the container centred.
    pub fn closed(radius_mm: f64, wall_n_mm: f64) -> Gripper {
        let mut g = Gripper::new(2.0 * radius_mm, radius_mm, 0.0, wall_n_mm, false);
        g.opening_mm = 2.0 * radius_mm - FORCE_LIMIT_N / g.stiffness_n_mm;
        g.target_mm = 0.0;
        g.force_n = FORCE_LIMIT_N;
        g
    }

    /// Commands the opening, mm (0 = fully closed on nothing).
    pub fn set_target(&mut self, opening_mm: f64) {
        self.target_mm = opening_mm.clamp(0.0, MAX_OPENING_MM);
    }

    /// Current opening, mm.
    pub fn opening_mm(&self) -> f64 {
        self.opening_mm
    }

    /// Grip force, N.
    pub fn force_n(&self) -> f64 {
        self.force_n
    }

    /// Whether both jaws hold the container.
    pub fn holding(&self) -> bool {
        self.force_n > PUSH_FORCE_N
    }

    /// Advances by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        let err = self.target_mm - self.opening_mm;
        if err > 0.0 {
            self.opening_mm += err.min(SPEED_MM_S * dt_s);
        } else if err < 0.0 {
            // Closing slows as the force approaches the limit and stalls there.
            let slow = (1.0 - self.force_n / FORCE_LIMIT_N).max(0.0);
            self.opening_mm -= (-err).min(SPEED_MM_S * dt_s * slow);
        }
        self.settle_contacts();
    }

    fn settle_contacts(&mut self) {
        let o = self.opening_mm;
        let r = self.radius_mm;
        if self.on_table {
            // A jaw that reaches the container pushes it along.
            let max_c = 0.5 * o - r;
            let min_c = r - 0.5 * o;
            // Squeezed between both jaws, it sits in the middle.
            self.center_mm = if max_c >= min_c {
                self.center_mm.clamp(min_c, max_c)
            } else {
                0.0
            };
        }
        let squeeze = 2.0 * r - o;
        self.force_n = if squeeze > 0.0 {
            squeeze * self.stiffness_n_mm
        } else {
            0.0
        };
    }

    /// Gap and force of jaw 1 (`jaw = 0`, at `+x`) or jaw 2 (`jaw = 1`).
    pub fn contact(&self, jaw: usize) -> JawContact {
        let half = 0.5 * self.opening_mm;
        let gap = if jaw == 0 {
            half - (self.center_mm + self.radius_mm)
        } else {
            half + self.center_mm - self.radius_mm
        };
        let touching = gap <= 1e-9;
        let force_n = if self.force_n > 0.0 {
            self.force_n
        } else if touching && self.on_table {
            PUSH_FORCE_N * 0.5
        } else {
            0.0
        };
        JawContact {
            gap_mm: gap.max(0.0),
            force_n,
        }
    }
}

/// Share of a taper gap that soft pads close under `force_n`.
pub fn conformity(force_n: f64) -> f64 {
    0.99 * force_n / (force_n + 0.25)
}

/// The contact layer under `force_n`, mm.
pub fn contact_mm(force_n: f64) -> f64 {
    CONTACT_MIN_MM + (CONTACT_FREE_MM - CONTACT_MIN_MM) * (-force_n / CONTACT_FORCE_N).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn closing_takes_two_seconds_and_stalls_at_the_force_limit() {
        let mut g = Gripper::new(90.0, 30.0, 0.0, 4.0, true);
        g.set_target(0.0);
        let mut t = 0.0f64;
        while g.contact(0).gap_mm > 0.0 {
            g.step(0.001);
            t += 0.001;
        }
        // 30 mm of travel at 45 mm/s.
        assert!((t - 30.0 / 45.0).abs() < 0.01, "{t}");
        for _ in 0..5000 {
            g.step(0.001);
        }
        assert!((g.force_n() - FORCE_LIMIT_N).abs() < 0.2, "{}", g.force_n());
        assert!(g.opening_mm() < 60.0 && g.holding());
        let mut free = Gripper::new(90.0, 30.0, 0.0, 2.0, true);
        free.set_target(0.0);
        free.step(1.0);
        assert!((free.opening_mm() - 45.0).abs() < 1e-9);
    }

    #[test]
    fn an_off_centre_container_is_touched_by_one_jaw_first_and_pushed() {
        let mut g = Gripper::new(90.0, 30.0, 6.0, 2.0, true);
        g.set_target(0.0);
        let mut first = None;
        for i in 0..3000 {
            g.step(0.001);
            let (a, b) = (g.contact(0).gap_mm, g.contact(1).gap_mm);
            if first.is_none() && (a == 0.0 || b == 0.0) {
                first = Some((i, a == 0.0));
            }
        }
        let (_, jaw1_first) = first.unwrap();
        assert!(jaw1_first);
        assert_eq!(g.contact(1).gap_mm, 0.0);
        assert!(g.holding());
    }

    #[test]
    fn softer_walls_are_squeezed_further() {
        let hard = Gripper::closed(30.0, 1000.0);
        let soft = Gripper::closed(30.0, 0.5);
        assert!(soft.opening_mm() < hard.opening_mm() - 10.0);
        assert!(contact_mm(10.0) < contact_mm(0.0));
        assert!(conformity(10.0) > 0.9 && conformity(0.0) == 0.0);
    }
}
