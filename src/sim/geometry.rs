//! Geometry of the content inside a tilted container: a frustum (a cylinder when both radii
//! agree) cut by a plane.
//!
//! Frame: the container's own. `z` runs up the axis from the inner bottom, `x` points to the
//! first jaw (electrodes e0-e4), which is also the side the container tips towards and pours
//! over. A plane of tilt `psi` and level `c` is the set `z cos(psi) - x sin(psi) = c`; content
//! lies where `z cos(psi) - x sin(psi) <= c`. For a liquid `psi` is the container's tilt (the
//! surface is level in the world); a granular bed keeps its surface at another `psi`, up to
//! its angle of repose away from level (see `flow.rs`).
//!
//! The volume below a plane is integrated exactly over thin cylindrical slabs (the integral
//! of a disk segment's area along a line has a closed form), so it is smooth in both `psi`
//! and `c` and exact for a cylinder. Inverting it — the level that holds a given volume — is
//! done once per container on a grid ([`VolumeTable`]) and then costs two binary searches,
//! which is what keeps a simulated pour at a few milliseconds of CPU.

use std::f64::consts::PI;
use std::sync::OnceLock;

/// Inner shape of a container, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frustum {
    /// Inner radius at the bottom.
    pub r_bottom: f64,
    /// Inner radius at the rim.
    pub r_top: f64,
    /// Inner height (bottom to rim).
    pub height: f64,
}

/// Area of the part `x >= a` of a disk of radius `r` centred at `x = 0`.
#[inline]
pub fn segment_area(a: f64, r: f64) -> f64 {
    if a <= -r {
        PI * r * r
    } else if a >= r {
        0.0
    } else {
        let q = a / r;
        r * r * q.acos() - a * (r * r - a * a).sqrt()
    }
}

/// A primitive of [`segment_area`] in `a` (continuous for every `a`).
#[inline]
fn segment_integral(a: f64, r: f64) -> f64 {
    if a <= -r {
        PI * r * r * a
    } else if a >= r {
        0.0
    } else {
        let s = r * r - a * a;
        a * segment_area(a, r) - (2.0 / 3.0) * s * s.sqrt()
    }
}

/// Slabs of the volume integral: the frustum is a stack of this many cylinders.
const SLABS: usize = 48;

impl Frustum {
    /// Inner radius at height `z` (clamped to the container).
    #[inline]
    pub fn radius_at(&self, z: f64) -> f64 {
        let z = z.clamp(0.0, self.height);
        self.r_bottom + (self.r_top - self.r_bottom) * z / self.height
    }

    /// dr/dz of the wall.
    #[inline]
    pub fn taper(&self) -> f64 {
        (self.r_top - self.r_bottom) / self.height
    }

    /// Whole inner volume, mm³.
    pub fn capacity(&self) -> f64 {
        let (a, b) = (self.r_bottom, self.r_top);
        PI * self.height * (a * a + a * b + b * b) / 3.0
    }

    /// Volume of the upright frustum up to height `h`, mm³.
    pub fn volume_upright(&self, h: f64) -> f64 {
        let h = h.clamp(0.0, self.height);
        let a = self.r_bottom;
        let b = self.radius_at(h);
        PI * h * (a * a + a * b + b * b) / 3.0
    }

    /// Range of `z cos(psi) - x sin(psi)` over the container: the levels at which a plane of
    /// tilt `psi` (0..=pi) first and last touches it.
    pub fn level_range(&self, psi: f64) -> (f64, f64) {
        let (s, c) = psi.sin_cos();
        let h = self.height;
        let lo = (-self.r_bottom * s).min(h * c - self.r_top * s);
        let hi = (self.r_bottom * s).max(h * c + self.r_top * s);
        (lo, hi)
    }

    /// Level of the lowest point of the rim for tilt `psi` (0..=pi): content above it spills.
    #[inline]
    pub fn lip_level(&self, psi: f64) -> f64 {
        let (s, c) = psi.sin_cos();
        self.height * c - self.r_top * s
    }

    /// Volume below the plane (`psi`, `level`), mm³.
    pub fn volume_below(&self, psi: f64, level: f64) -> f64 {
        let (s, c) = psi.sin_cos();
        let dz = self.height / SLABS as f64;
        let mut v = 0.0;
        if s.abs() < 1e-12 {
            // Level plane across the axis (upright, or upside down for psi = pi).
            for i in 0..SLABS {
                let z0 = i as f64 * dz;
                let r = self.radius_at(z0 + 0.5 * dz);
                let below = if c > 0.0 {
                    (level / c - z0).clamp(0.0, dz)
                } else {
                    (z0 + dz - level / c).clamp(0.0, dz)
                };
                v += PI * r * r * below;
            }
            return v;
        }
        for i in 0..SLABS {
            let z0 = i as f64 * dz;
            let r = self.radius_at(z0 + 0.5 * dz);
            // Content at height z is the part x >= a(z) of the disk.
            let a0 = (z0 * c - level) / s;
            let a1 = ((z0 + dz) * c - level) / s;
            let da = a1 - a0;
            v += if da.abs() > 1e-9 * r {
                dz * (segment_integral(a1, r) - segment_integral(a0, r)) / da
            } else {
                dz * segment_area(0.5 * (a0 + a1), r)
            };
        }
        v
    }

    /// Fraction (0..=1) of a patch of the wall that lies below the plane (`psi`, `level`):
    /// the patch spans heights `z0..z1` and the azimuths within `half_angle` of the `x` axis on
    /// `side` +1 (first jaw) or -1 (second jaw). Heights outside the container count as dry.
    /// Exact along the height (the condition is linear in `z` on a frustum's wall), 3-point
    /// Gauss-Legendre across the width.
    pub fn wetted_fraction(
        &self,
        psi: f64,
        level: f64,
        side: f64,
        z0: f64,
        z1: f64,
        half_angle: f64,
    ) -> f64 {
        const NODES: [(f64, f64); 3] = [
            (-0.774_596_669_241_483_4, 5.0 / 18.0),
            (0.0, 8.0 / 18.0),
            (0.774_596_669_241_483_4, 5.0 / 18.0),
        ];
        let span = z1 - z0;
        if span <= 0.0 {
            return 0.0;
        }
        let lo = z0.max(0.0);
        let hi = z1.min(self.height);
        if hi <= lo {
            return 0.0;
        }
        let (s, c) = psi.sin_cos();
        let k = self.taper();
        let mut frac = 0.0;
        for (node, weight) in NODES {
            let cphi = (node * half_angle).cos();
            // z c - side (r_b + k z) cphi s <= level  <=>  a z <= b
            let a = c - side * k * cphi * s;
            let b = level + side * self.r_bottom * cphi * s;
            let wet = if a.abs() < 1e-12 {
                if b >= 0.0 {
                    hi - lo
                } else {
                    0.0
                }
            } else if a > 0.0 {
                (b / a).clamp(lo, hi) - lo
            } else {
                hi - (b / a).clamp(lo, hi)
            };
            frac += weight * wet;
        }
        frac / span
    }
}

impl Frustum {
    /// Thickness of the content along the inward normal of the wall at height `z` on `side`
    /// (+1 first jaw, -1 second), mm: 0 where the wall there is dry, up to the diameter.
    pub fn depth_behind_wall(&self, psi: f64, level: f64, side: f64, z: f64) -> f64 {
        if !(0.0..=self.height).contains(&z) {
            return 0.0;
        }
        let r = self.radius_at(z);
        let (s, c) = psi.sin_cos();
        let above = level - z * c;
        if s.abs() < 1e-9 {
            return if above >= 0.0 { 2.0 * r } else { 0.0 };
        }
        // Points x = side (r - d) inward; content where z c - x s <= level.
        if side > 0.0 {
            // d <= r + above / s
            (r + above / s).clamp(0.0, 2.0 * r)
        } else if r - above / s <= 0.0 {
            // d >= r - above / s: wet at the wall, deep to the far side.
            2.0 * r
        } else {
            0.0
        }
    }
}

/// Tilt steps of a [`VolumeTable`] (1 degree from 0 to 180).
const TILTS: usize = 181;
/// Levels per tilt row of a [`VolumeTable`].
const LEVELS: usize = 128;

/// The level that holds a volume, tabulated per container over tilt and level.
#[derive(Debug, Clone)]
pub struct VolumeTable {
    frustum: Frustum,
    /// Per tilt row: lowest level, level step.
    rows: Vec<(f64, f64)>,
    /// `volumes[row * LEVELS + j]`: volume below level `lo + j step`.
    volumes: Vec<f64>,
    /// Volume the container holds up to its lip, per tilt row.
    lip_volumes: Vec<f64>,
}

impl VolumeTable {
    /// Tabulates `frustum` (about 1.1 million segment integrals: tens of milliseconds).
    pub fn new(frustum: Frustum) -> Self {
        let mut rows = Vec::with_capacity(TILTS);
        let mut volumes = Vec::with_capacity(TILTS * LEVELS);
        let mut lip_volumes = Vec::with_capacity(TILTS);
        for i in 0..TILTS {
            let psi = Self::tilt_of_row(i);
            let (lo, hi) = frustum.level_range(psi);
            let step = (hi - lo) / (LEVELS - 1) as f64;
            rows.push((lo, step));
            let mut last: f64 = 0.0;
            for j in 0..LEVELS {
                // Monotone by construction; max() guards rounding.
                let v = if j == 0 {
                    0.0
                } else {
                    frustum.volume_below(psi, lo + j as f64 * step).max(last)
                };
                volumes.push(v);
                last = v;
            }
            lip_volumes.push(frustum.volume_below(psi, frustum.lip_level(psi)));
        }
        VolumeTable {
            frustum,
            rows,
            volumes,
            lip_volumes,
        }
    }

    /// The shared table of a container shape, built on first use.
    pub fn cached(index: usize, frustum: Frustum) -> &'static VolumeTable {
        static CACHE: [OnceLock<VolumeTable>; 9] = [const { OnceLock::new() }; 9];
        let table = CACHE[index].get_or_init(|| VolumeTable::new(frustum));
        assert_eq!(
            table.frustum, frustum,
            "volume table cache keyed by container"
        );
        table
    }

    /// The shape.
    pub fn frustum(&self) -> &Frustum {
        &self.frustum
    }

    fn tilt_of_row(i: usize) -> f64 {
        (i as f64).to_radians()
    }

    /// Row below `psi` and the weight of the row above.
    #[inline]
    fn row(psi: f64) -> (usize, f64) {
        let x = psi.to_degrees().clamp(0.0, (TILTS - 1) as f64);
        let i = (x.floor() as usize).min(TILTS - 2);
        (i, x - i as f64)
    }

    #[inline]
    fn level_in_row(&self, i: usize, v: f64) -> f64 {
        let (lo, step) = self.rows[i];
        let vs = &self.volumes[i * LEVELS..(i + 1) * LEVELS];
        if v <= 0.0 {
            return lo;
        }
        if v >= vs[LEVELS - 1] {
            return lo + step * (LEVELS - 1) as f64;
        }
        // First index whose volume exceeds v (>= 1 since vs[0] = 0 < v).
        let j = vs.partition_point(|&x| x <= v);
        let (v0, v1) = (vs[j - 1], vs[j]);
        let f = if v1 > v0 { (v - v0) / (v1 - v0) } else { 0.0 };
        lo + step * ((j - 1) as f64 + f)
    }

    /// Level of the plane of tilt `psi` below which the volume `v` (mm³) lies.
    #[inline]
    pub fn level(&self, psi: f64, v: f64) -> f64 {
        let (i, w) = Self::row(psi);
        let a = self.level_in_row(i, v);
        let b = self.level_in_row(i + 1, v);
        // Interpolate the height above the row's lowest level, which varies smoothly.
        a + (b - a) * w
    }

    /// Volume the container holds below its lip at tilt `psi`, mm³.
    #[inline]
    pub fn lip_volume(&self, psi: f64) -> f64 {
        let (i, w) = Self::row(psi);
        self.lip_volumes[i] + (self.lip_volumes[i + 1] - self.lip_volumes[i]) * w
    }

    /// Height of the content's surface above the lip at tilt `psi` holding `v` (0 when the
    /// content is below the lip), mm.
    #[inline]
    pub fn head(&self, psi: f64, v: f64) -> f64 {
        if v <= self.lip_volume(psi) {
            0.0
        } else {
            (self.level(psi, v) - self.frustum.lip_level(psi)).max(0.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cup() -> Frustum {
        Frustum {
            r_bottom: 28.0,
            r_top: 32.0,
            height: 110.0,
        }
    }

    #[test]
    fn upright_volume_matches_closed_form() {
        let f = cup();
        for h in [0.0, 10.0, 55.0, 110.0] {
            let a = f.volume_below(0.0, h);
            let b = f.volume_upright(h);
            assert!((a - b).abs() < 1e-3 * b.max(1.0), "{h}: {a} vs {b}");
        }
        assert!((f.volume_upright(110.0) - f.capacity()).abs() < 1e-6 * f.capacity());
    }

    #[test]
    fn tilted_cylinder_volume_is_exact() {
        // A level plane through the centre of a tilted cylinder's middle cuts it in half.
        let f = Frustum {
            r_bottom: 30.0,
            r_top: 30.0,
            height: 100.0,
        };
        for deg in [5.0f64, 30.0, 60.0, 89.0, 90.0, 120.0] {
            let psi = deg.to_radians();
            let mid = 50.0 * psi.cos();
            let v = f.volume_below(psi, mid);
            assert!(
                (v - 0.5 * f.capacity()).abs() < 1e-6 * f.capacity(),
                "{deg}: {v}"
            );
            let (lo, hi) = f.level_range(psi);
            assert!(f.volume_below(psi, lo) < 1e-6 * f.capacity());
            assert!((f.volume_below(psi, hi) - f.capacity()).abs() < 1e-6 * f.capacity());
        }
    }

    #[test]
    fn volume_is_continuous_near_upright() {
        let f = cup();
        let a = f.volume_below(0.0, 50.0);
        let b = f.volume_below(1e-6, 50.0);
        let c = f.volume_below(0.01, 50.0);
        assert!((a - b).abs() < 1e-3 * a);
        assert!((a - c).abs() < 2e-3 * a);
    }

    #[test]
    fn table_inverts_volume() {
        let f = cup();
        let t = VolumeTable::new(f);
        for deg in [0.0f64, 0.5, 17.3, 45.0, 62.0, 90.0, 110.0] {
            let psi = deg.to_radians();
            for frac in [0.01, 0.2, 0.45, 0.7] {
                let v = frac * f.capacity();
                let c = t.level(psi, v);
                let back = f.volume_below(psi, c);
                assert!(
                    (back - v).abs() < 0.01 * v + 50.0,
                    "{deg} {frac}: {back} vs {v}"
                );
            }
        }
    }

    #[test]
    fn lip_volume_falls_with_tilt_and_vanishes_past_horizontal() {
        let f = cup();
        let t = VolumeTable::new(f);
        assert!((t.lip_volume(0.0) - f.capacity()).abs() < 1e-6 * f.capacity());
        let mut last = f64::INFINITY;
        for deg in 0..=180 {
            let v = t.lip_volume((deg as f64).to_radians());
            assert!(v <= last + 1e-6, "{deg}");
            last = v;
        }
        assert!(t.lip_volume(100f64.to_radians()) < 1.0);
        assert_eq!(t.head(0.3, 0.5 * t.lip_volume(0.3)), 0.0);
        assert!(t.head(0.3, 1.2 * t.lip_volume(0.3)) > 0.0);
    }

    #[test]
    fn wetted_fraction_is_monotone_in_level() {
        let f = cup();
        for deg in [0.0f64, 20.0, 70.0, 100.0] {
            let psi = deg.to_radians();
            for side in [1.0, -1.0] {
                let mut last = 0.0;
                for i in 0..200 {
                    let c = -60.0 + i as f64;
                    let w = f.wetted_fraction(psi, c, side, 40.0, 56.0, 0.3);
                    assert!((0.0..=1.0).contains(&w) && w >= last - 1e-12);
                    last = w;
                }
            }
        }
        // Upright: a patch half under the level is half wet.
        let w = f.wetted_fraction(0.0, 48.0, 1.0, 40.0, 56.0, 0.3);
        assert!((w - 0.5).abs() < 1e-9);
        // Tilted towards the first jaw: its side is wetter.
        let a = f.wetted_fraction(0.4, 48.0 * 0.4f64.cos(), 1.0, 40.0, 56.0, 0.3);
        let b = f.wetted_fraction(0.4, 48.0 * 0.4f64.cos(), -1.0, 40.0, 56.0, 0.3);
        assert!(a > 0.9 && b < 0.1, "{a} {b}");
    }
}
