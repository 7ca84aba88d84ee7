//! The scale under the receiving cup: a load cell with the cup on it (a damped spring-mass
//! system driven by the weight on the pan plus the falling stream's impact force), read by an
//! HX711 at 10 Hz (each reading the average over its conversion period) with noise, slow
//! drift and a calibration gain.

use super::flow::G_MM_S2;
use crate::rng::Rng;

/// Settings of the scale.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScaleConfig {
    /// Natural frequency of the pan with the empty cup, Hz.
    pub natural_hz: f64,
    /// Damping ratio.
    pub damping: f64,
    /// Mass of the pan and the receiving cup, g (the content adds to it).
    pub tare_g: f64,
    /// Readings per second.
    pub rate_hz: f64,
    /// White noise of a reading, g rms.
    pub noise_g: f64,
    /// Random-walk drift, g per sqrt(s).
    pub drift_g_sqrt_s: f64,
    /// Calibration gain: reading / true grams. The real recordings end about 1.3 % above
    /// their 150 g fills (152 g for water, vinegar, rice, lentils), so the simulated scale
    /// reads that much high by default.
    pub gain: f64,
}

impl Default for ScaleConfig {
    fn default() -> Self {
        ScaleConfig {
            natural_hz: 12.0,
            damping: 0.3,
            tare_g: 250.0,
            rate_hz: 10.0,
            noise_g: 0.5,
            drift_g_sqrt_s: 0.08,
            gain: 1.013,
        }
    }
}

/// The scale's state.
#[derive(Debug, Clone)]
pub struct Scale {
    cfg: ScaleConfig,
    stiffness: f64,
    /// Deflection in grams-force equivalent, and its rate.
    y_g: f64,
    v_g_s: f64,
    acc_g_s: f64,
    acc_t: f64,
    next_reading_t: f64,
    reading_g: f64,
    reading_t: f64,
    drift_g: f64,
    rng: Rng,
}

impl Scale {
    /// A tared scale with nothing in the cup at time 0.
    pub fn new(cfg: ScaleConfig, rng: Rng) -> Scale {
        let w = std::f64::consts::TAU * cfg.natural_hz;
        Scale {
            stiffness: w * w * cfg.tare_g,
            cfg,
            y_g: 0.0,
            v_g_s: 0.0,
            acc_g_s: 0.0,
            acc_t: 0.0,
            next_reading_t: 1.0 / cfg.rate_hz,
            reading_g: 0.0,
            reading_t: 0.0,
            drift_g: 0.0,
            rng,
        }
    }

    /// Advances from `t` by `dt` with `mass_g` in the cup and an impact force of `impact_g`
    /// grams-force from the stream.
    pub fn step(&mut self, t: f64, dt: f64, mass_g: f64, impact_g: f64) {
        // m y'' = k (F - y) - c y', in grams-force; semi-implicit Euler (stable at dt <= 2 ms).
        let m = self.cfg.tare_g + mass_g;
        let w2 = self.stiffness / m;
        let c = 2.0 * self.cfg.damping * w2.sqrt();
        let a = w2 * (mass_g + impact_g - self.y_g) - c * self.v_g_s;
        self.v_g_s += a * dt;
        self.y_g += self.v_g_s * dt;
        self.acc_g_s += self.y_g * dt;
        self.acc_t += dt;
        let now = t + dt;
        if now + 1e-12 >= self.next_reading_t {
            self.drift_g +=
                self.cfg.drift_g_sqrt_s * (self.acc_t.max(1e-9)).sqrt() * self.rng.normal();
            let mean = self.acc_g_s / self.acc_t.max(1e-12);
            self.reading_g =
                self.cfg.gain * mean + self.drift_g + self.cfg.noise_g * self.rng.normal();
            self.reading_t = self.next_reading_t;
            self.next_reading_t += 1.0 / self.cfg.rate_hz;
            self.acc_g_s = 0.0;
            self.acc_t = 0.0;
        }
    }

    /// The last completed reading, g.
    pub fn reading_g(&self) -> f64 {
        self.reading_g
    }

    /// When the last reading completed, s (0 before the first).
    pub fn reading_t(&self) -> f64 {
        self.reading_t
    }
}

/// Impact force of a stream, grams-force, from the momentum (g mm/s) landing in `dt`.
pub fn impact_g(momentum_g_mm_s: f64, dt: f64) -> f64 {
    momentum_g_mm_s / dt / G_MM_S2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settles_on_the_mass_times_gain_at_10_hz() {
        let cfg = ScaleConfig {
            noise_g: 0.0,
            drift_g_sqrt_s: 0.0,
            ..ScaleConfig::default()
        };
        let mut s = Scale::new(cfg, Rng::seed_from_u64(3));
        let dt = 0.001;
        let mut readings = 0i32;
        let mut last_t = 0.0;
        for i in 0..5000 {
            s.step(i as f64 * dt, dt, 100.0, 0.0);
            if s.reading_t() != last_t {
                readings += 1;
                last_t = s.reading_t();
            }
        }
        assert!((readings - 50i32).abs() <= 1, "{readings}");
        assert!((s.reading_g() - 101.3).abs() < 0.05, "{}", s.reading_g());
    }

    #[test]
    fn the_stream_pushes_the_reading_up() {
        let cfg = ScaleConfig {
            noise_g: 0.0,
            drift_g_sqrt_s: 0.0,
            gain: 1.0,
            ..ScaleConfig::default()
        };
        let mut s = Scale::new(cfg, Rng::seed_from_u64(3));
        for i in 0..3000 {
            s.step(i as f64 * 0.001, 0.001, 50.0, 8.0);
        }
        assert!((s.reading_g() - 58.0).abs() < 0.05);
        // 60 g/s landing at 1.7 m/s pushes with about 10 g.
        let f = impact_g(0.06 * 1700.0, 0.001);
        assert!((f - 10.4).abs() < 0.1, "{f}");
    }
}
