//! Overpoured Weight Estimation: how much still reaches the receiver after rotate-back begins,
//! and the stop weight that makes the total land on the target.
//!
//! Per substance, `overpour_g(x, r) = c0 + c1 x + c2 x^2 + c3 r`, `x` being the controller's
//! estimate of grams poured at the moment it began rotating back (not the scale's reading: the
//! polynomial absorbs whatever the estimate lags or leads the flow) and `r` the flow the
//! controller saw then, g/s ([`robocap_controller::StopQuery::flow_g_s`]: the estimate's rise
//! over the last 0.2 s). The paper's OWE is `c3 = 0`. The stop weight solves
//! `x + overpour_g(x, r) = target`, less an optional `extra_margin_g` (the authors' controller
//! subtracted one per substance): once per pour at the fit's mean flow `flow_ref_g_s` for the
//! plan ([`OweCalibration::plan`]: what users are shown and what is checked against the fitted
//! range), and, when `c3 != 0`, on every tick at the flow of the moment
//! ([`OweCalibration::stop_weight_at`], the overpour rule's decision).
//!
//! One calibration file per substance, `calibration/owe-<substance>.toml`:
//!
//! ```toml
//! format = "robocap-owe/1"    # "robocap-owe/2" when c3 is present
//! substance = "water"
//! c0 = 5.1841583
//! c1 = 0.49093983
//! c2 = -0.00267289
//! c3 = 0.12                   # optional, default 0 (robocap-owe/2 only): g per g/s
//! extra_margin_g = 3.1        # optional, default 0
//! fit_range_g = [30.0, 100.0] # estimates the fit saw; targets outside are warned about
//! flow_ref_g_s = 61.5         # robocap-owe/2: the fit's mean flow (needed when c3 != 0)
//! flow_range_g_s = [40.0, 80.0] # optional: the flows the fit saw
//! source = "..."              # where the numbers came from
//! ```
//!
//! A calibration with `c3 = 0` is written as `robocap-owe/1`, exactly as before; one with a
//! flow term as `robocap-owe/2`. Any further keys (fit statistics, the pours it was fitted on)
//! are kept when read and written back unchanged.

use super::provenance::Provenance;
use robocap_controller::StopPlan;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// How far beyond its fitted range of estimates a polynomial is still used, as a share of the
/// range's width (at least [`MIN_NEAR_G`]): near the range a quadratic fit is still a fair
/// interpolation; far beyond it its curvature is anyone's guess.
const NEAR_SHARE: f64 = 0.25;
/// The least extrapolation allowed, grams.
const MIN_NEAR_G: f64 = 5.0;

/// The stop weight may exceed the target by this factor at most (an estimate that runs far
/// ahead of the flow); beyond, the polynomial is not trusted.
const MAX_STOP_OVER_TARGET: f64 = 2.0;

/// Format tag of an OWE calibration file without a flow term (`c3 = 0`).
pub const FORMAT: &str = "robocap-owe/1";
/// Format tag of an OWE calibration file with a flow term (`c3`, `flow_ref_g_s`).
pub const FORMAT_FLOW: &str = "robocap-owe/2";

/// Why a calibration could not be read or used.
#[derive(Debug, thiserror::Error)]
pub enum OweError {
    /// The calibration file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The calibration file.
        path: PathBuf,
        /// What the file system said.
        source: std::io::Error,
    },
    /// The file is not TOML of the calibration's shape (or the calibration would not serialise).
    #[error("{path}: {message}")]
    Parse {
        /// The calibration file.
        path: PathBuf,
        /// The TOML parser's (or serialiser's) message, with line and column.
        message: String,
    },
    /// The file parsed but one field holds a value robocap refuses (wrong format tag, a
    /// coefficient out of bounds, a substance other than the file name's).
    #[error("{path}: field `{field}`: {message}")]
    Field {
        /// The calibration file.
        path: PathBuf,
        /// The offending key, as spelled in the file.
        field: &'static str,
        /// What is wrong with its value.
        message: String,
    },
    #[error(
        "a {target_g} g target of `{substance}` needs a stop weight of {stop_g:.1} g, outside what \
         its overpour polynomial was fitted on ({lo:.1}-{hi:.1} g, usable to {min:.1}-{max:.1} g); \
         collect pours that stop there and refit (robocap collect-owe, robocap-train owe)"
    )]
    /// The target needs a stop weight too far outside the estimates the polynomial was fitted
    /// on to trust its extrapolation.
    OutsideFitRange {
        /// The substance whose calibration was asked.
        substance: String,
        /// The requested pour, grams.
        target_g: f64,
        /// The stop weight the polynomial gives, grams.
        stop_g: f64,
        /// Lower end of `fit_range_g`, grams.
        lo: f64,
        /// Upper end of `fit_range_g`, grams.
        hi: f64,
        /// Least stop weight still used (`lo` less the allowed extrapolation, at least 0), grams.
        min: f64,
        /// Greatest stop weight still used (`hi` plus the allowed extrapolation), grams.
        max: f64,
    },
    /// No `owe-<substance>.toml` in the calibration directory.
    #[error("no overpour calibration for `{substance}` (looked for {looked})")]
    Missing {
        /// The substance asked for.
        substance: String,
        /// The path that was looked for, for the message.
        looked: String,
    },
    #[error(
        "the overpour polynomial of `{substance}` has no stop weight for a {target_g} g target \
         between 0 and twice the target (c0 = {c0}, c1 = {c1}, c2 = {c2}{})",
        flow_note(*.c3, *.flow_g_s)
    )]
    /// `x + overpour_g(x, r) = target` has no root in `[0, 2 target]` at the plan's flow (or
    /// the target is not a positive number of grams).
    NoStopWeight {
        /// The substance whose calibration was asked.
        substance: String,
        /// The requested pour, grams.
        target_g: f64,
        /// The polynomial's constant term, grams.
        c0: f64,
        /// Its linear coefficient, grams of overpour per gram of estimate.
        c1: f64,
        /// Its quadratic coefficient, per gram.
        c2: f64,
        /// Its flow coefficient, grams per g/s (0 without a flow term).
        c3: f64,
        /// The flow the plan was made at, g/s ([`OweCalibration::flow_ref_g_s`], 0 without).
        flow_g_s: f64,
    },
}

fn flow_note(c3: f64, flow_g_s: f64) -> String {
    if c3 == 0.0 {
        String::new()
    } else {
        format!(", c3 = {c3} at a flow of {flow_g_s} g/s")
    }
}

/// Largest grams an OWE file may give (`c0`, `extra_margin_g`, `fit_range_g`).
pub const MAX_GRAMS: f64 = 10_000.0;
/// Largest magnitude of `c1` and `c2`, and of `c3` (grams per g/s).
pub const MAX_COEFFICIENT: f64 = 1_000.0;
/// Largest flow an OWE file may give (`flow_ref_g_s`, `flow_range_g_s`), g/s.
pub const MAX_FLOW_G_S: f64 = 10_000.0;

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The numbers of a calibration that the stop decision needs, `Copy` and allocation-free for
/// the control thread ([`OweCalibration::coefficients`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OweCoefficients {
    /// `[c0, c1, c2, c3]` of `overpour_g(x, r) = c0 + c1 x + c2 x^2 + c3 r`.
    pub c: [f64; 4],
    /// Grams subtracted from the solved stop weight.
    pub extra_margin_g: f64,
}

impl OweCoefficients {
    /// Grams expected to follow a rotate-back begun at estimate `x_g` and flow `flow_g_s`.
    pub fn overpour_g(&self, x_g: f64, flow_g_s: f64) -> f64 {
        let [c0, c1, c2, c3] = self.c;
        c0 + c1 * x_g + c2 * x_g * x_g + c3 * flow_g_s
    }

    /// The root `x` of `x + overpour_g(x, flow_g_s) = target_g` in `[0, 2 target]` (the one
    /// nearest the linear solution when both are), before the margin; `None` when none lies
    /// there. Allocates nothing.
    pub fn root_g(&self, target_g: f64, flow_g_s: f64) -> Option<f64> {
        if !(target_g.is_finite() && target_g > 0.0 && flow_g_s.is_finite()) {
            return None;
        }
        let [c0, c1, c2, c3] = self.c;
        // c2 x^2 + (1 + c1) x + (c0 + c3 r - target) = 0
        let (a, b, c) = (c2, 1.0 + c1, c0 + c3 * flow_g_s - target_g);
        let linear = if b != 0.0 { -c / b } else { f64::NAN };
        let upper = MAX_STOP_OVER_TARGET * target_g;
        let in_range = |x: f64| x.is_finite() && (-1e-9..=upper + 1e-9).contains(&x);
        let root = if a.abs() < 1e-12 {
            Some(linear).filter(|&x| in_range(x))
        } else {
            let disc = b * b - 4.0 * a * c;
            if disc < 0.0 {
                None
            } else {
                // The numerically stable pair of roots.
                let q = -0.5 * (b + b.signum() * disc.sqrt());
                let roots = [q / a, if q != 0.0 { c / q } else { f64::NAN }];
                roots.into_iter().filter(|&x| in_range(x)).min_by(|x, y| {
                    let key = |r: &f64| {
                        if linear.is_finite() {
                            (r - linear).abs()
                        } else {
                            *r
                        }
                    };
                    key(x).total_cmp(&key(y))
                })
            }
        };
        root.map(|x| x.clamp(0.0, upper))
    }

    /// The stop weight for `target_g` at flow `flow_g_s`: [`OweCoefficients::root_g`] less
    /// the margin, floored at 0. Allocates nothing.
    pub fn stop_weight_g(&self, target_g: f64, flow_g_s: f64) -> Option<f64> {
        self.root_g(target_g, flow_g_s)
            .map(|x| (x - self.extra_margin_g).max(0.0))
    }
}

/// One substance's overpour polynomial, as stored in `calibration/owe-<substance>.toml`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OweCalibration {
    /// Format tag, [`FORMAT`] (checked at load).
    pub format: String,
    /// The substance this polynomial is for; must match the file name's.
    pub substance: String,
    /// Constant term of `overpour_g(x)`, grams (bounded by [`MAX_GRAMS`]).
    pub c0: f64,
    /// Linear coefficient, grams of overpour per gram of estimate (bounded by
    /// [`MAX_COEFFICIENT`]).
    pub c1: f64,
    /// Quadratic coefficient, per gram (bounded by [`MAX_COEFFICIENT`]).
    pub c2: f64,
    /// Flow coefficient, grams of overpour per g/s of flow at rotate-back (bounded by
    /// [`MAX_COEFFICIENT`]); 0 when absent, as in every `robocap-owe/1` file.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub c3: f64,
    /// Grams subtracted from the solved stop weight (the authors' per-substance safety margin),
    /// 0 when absent.
    #[serde(default)]
    pub extra_margin_g: f64,
    /// Range of estimates `x` the fit saw, grams.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fit_range_g: Option<[f64; 2]>,
    /// The mean flow of the fit's pours, g/s: the plan's stop weight (shown to users, checked
    /// against `fit_range_g`) is the one at this flow. Needed when `c3 != 0`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow_ref_g_s: Option<f64>,
    /// Range of flows the fit saw, g/s; the rule reads the flow within it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flow_range_g_s: Option<[f64; 2]>,
    /// Where the numbers came from.
    #[serde(default)]
    pub source: String,
    /// What the calibration was fitted for (PWP, speeds, container, fills, rig), checked by
    /// `robocap pour` against its setup; `None` in files written before it existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<Provenance>,
    /// Keys this version does not know, kept as they were.
    #[serde(flatten)]
    pub extra: toml::Table,
}

impl OweCalibration {
    /// A calibration from coefficients.
    pub fn new(substance: impl Into<String>, c: [f64; 3]) -> OweCalibration {
        OweCalibration {
            format: FORMAT.into(),
            substance: substance.into(),
            c0: c[0],
            c1: c[1],
            c2: c[2],
            c3: 0.0,
            extra_margin_g: 0.0,
            fit_range_g: None,
            flow_ref_g_s: None,
            flow_range_g_s: None,
            source: String::new(),
            provenance: None,
            extra: toml::Table::new(),
        }
    }

    /// The same calibration with a flow term: `c3` grams per g/s, its plan made at
    /// `flow_ref_g_s`, the fit's flows `flow_range_g_s`; the format becomes [`FORMAT_FLOW`]
    /// unless `c3` is 0.
    pub fn with_flow(
        mut self,
        c3: f64,
        flow_ref_g_s: f64,
        flow_range_g_s: Option<[f64; 2]>,
    ) -> OweCalibration {
        self.c3 = c3;
        self.flow_ref_g_s = Some(flow_ref_g_s);
        self.flow_range_g_s = flow_range_g_s;
        self.format = self.written_format().into();
        self
    }

    /// Whether the overpour depends on the flow (`c3 != 0`): the rule then moves the stop
    /// weight with the flow it sees.
    pub fn has_flow(&self) -> bool {
        self.c3 != 0.0
    }

    /// The format tag this calibration is written with: [`FORMAT_FLOW`] with a flow term,
    /// [`FORMAT`] without.
    pub fn written_format(&self) -> &'static str {
        if self.has_flow() {
            FORMAT_FLOW
        } else {
            FORMAT
        }
    }

    /// The flow the plan is made at, g/s: `flow_ref_g_s`, 0 without.
    pub fn plan_flow_g_s(&self) -> f64 {
        self.flow_ref_g_s.unwrap_or(0.0)
    }

    /// What the stop decision needs, `Copy` for the control thread.
    pub fn coefficients(&self) -> OweCoefficients {
        OweCoefficients {
            c: [self.c0, self.c1, self.c2, self.c3],
            extra_margin_g: self.extra_margin_g,
        }
    }

    /// Grams expected to follow a rotate-back begun at estimate `x_g`, at the plan's flow
    /// ([`OweCalibration::plan_flow_g_s`]; the flow does not matter when `c3 = 0`).
    pub fn overpour_g(&self, x_g: f64) -> f64 {
        self.overpour_at_g(x_g, self.plan_flow_g_s())
    }

    /// Grams expected to follow a rotate-back begun at estimate `x_g` and flow `flow_g_s`.
    pub fn overpour_at_g(&self, x_g: f64, flow_g_s: f64) -> f64 {
        self.coefficients().overpour_g(x_g, flow_g_s)
    }

    /// The stop weight for `target_g` at flow `flow_g_s` (g/s): the root of
    /// `x + overpour_g(x, flow) = target` chosen as [`OweCalibration::plan`] chooses it, less
    /// the margin; `None` when no root lies in `[0, 2 target]`. No range check and no
    /// allocation: the overpour rule calls it on the control thread.
    pub fn stop_weight_at(&self, target_g: f64, flow_g_s: f64) -> Option<f64> {
        self.coefficients().stop_weight_g(target_g, flow_g_s)
    }

    /// The stop weight for `target_g`: the root of `x + overpour(x) = target` in
    /// `[0, 2 target]` (the one nearest the linear solution when both are), less the margin,
    /// floored at 0; with a flow term, at the fit's mean flow `flow_ref_g_s`. The overpour is
    /// negative where the estimate runs ahead of the flow (the stop weight then lies above the
    /// target). Fails when no root lies in range, which a sane polynomial never does for
    /// targets it was fitted for, or when that stop weight lies too far outside `fit_range_g`.
    pub fn plan(&self, target_g: f64) -> Result<StopPlan, OweError> {
        let flow_g_s = self.plan_flow_g_s();
        let no_root = || OweError::NoStopWeight {
            substance: self.substance.clone(),
            target_g,
            c0: self.c0,
            c1: self.c1,
            c2: self.c2,
            c3: self.c3,
            flow_g_s,
        };
        let stop = self
            .stop_weight_at(target_g, flow_g_s)
            .ok_or_else(no_root)?;
        let extrapolated = self
            .fit_range_g
            .is_some_and(|[lo, hi]| stop < lo - 1e-9 || stop > hi + 1e-9);
        if let Some([lo, hi]) = self.fit_range_g {
            let near = (NEAR_SHARE * (hi - lo)).max(MIN_NEAR_G);
            let (min, max) = ((lo - near).max(0.0), hi + near);
            if stop < min - 1e-9 || stop > max + 1e-9 {
                return Err(OweError::OutsideFitRange {
                    substance: self.substance.clone(),
                    target_g,
                    stop_g: stop,
                    lo,
                    hi,
                    min,
                    max,
                });
            }
        }
        Ok(StopPlan {
            target_g,
            stop_weight_g: stop,
            expected_overpour_g: self.overpour_g(stop),
            extrapolated,
        })
    }

    /// Checks what a file must hold.
    fn validate(&self, path: &Path) -> Result<(), OweError> {
        let field = |field, message: String| OweError::Field {
            path: path.to_owned(),
            field,
            message,
        };
        if self.format != FORMAT && self.format != FORMAT_FLOW {
            return Err(field(
                "format",
                format!(
                    "expected \"{FORMAT}\" or \"{FORMAT_FLOW}\", found \"{}\"",
                    self.format
                ),
            ));
        }
        // Bounds far past any real fit (the authors' |c0| < 20 g, |c1| < 1, |c2| < 0.01), so
        // that no product of them overflows for any target robocap accepts.
        for (name, v, max) in [
            ("c0", self.c0, MAX_GRAMS),
            ("c1", self.c1, MAX_COEFFICIENT),
            ("c2", self.c2, MAX_COEFFICIENT),
            ("c3", self.c3, MAX_COEFFICIENT),
        ] {
            if !(v.is_finite() && v.abs() <= max) {
                return Err(field(
                    name,
                    format!("{v} is not a finite number within +-{max}"),
                ));
            }
        }
        if !(self.extra_margin_g.is_finite() && (0.0..=MAX_GRAMS).contains(&self.extra_margin_g)) {
            return Err(field(
                "extra_margin_g",
                format!(
                    "{} is not a number of grams in [0, {MAX_GRAMS}]",
                    self.extra_margin_g
                ),
            ));
        }
        if let Some([lo, hi]) = self.fit_range_g {
            let grams = |v: f64| v.is_finite() && (0.0..=MAX_GRAMS).contains(&v);
            if !(grams(lo) && grams(hi) && lo <= hi) {
                return Err(field(
                    "fit_range_g",
                    format!("[{lo}, {hi}] is not a range of grams within [0, {MAX_GRAMS}]"),
                ));
            }
        }
        let flow = |v: f64| v.is_finite() && (0.0..=MAX_FLOW_G_S).contains(&v);
        if let Some(r) = self.flow_ref_g_s {
            if !flow(r) {
                return Err(field(
                    "flow_ref_g_s",
                    format!("{r} is not a flow in g/s within [0, {MAX_FLOW_G_S}]"),
                ));
            }
        }
        if let Some([lo, hi]) = self.flow_range_g_s {
            if !(flow(lo) && flow(hi) && lo <= hi) {
                return Err(field(
                    "flow_range_g_s",
                    format!("[{lo}, {hi}] is not a range of g/s within [0, {MAX_FLOW_G_S}]"),
                ));
            }
        }
        if let Some(p) = &self.provenance {
            validate_provenance(p).map_err(|(name, message)| field(name, message))?;
        }
        if self.has_flow() {
            if self.format == FORMAT {
                return Err(field(
                    "c3",
                    format!(
                        "a flow term needs format \"{FORMAT_FLOW}\", the file says \"{FORMAT}\""
                    ),
                ));
            }
            if self.flow_ref_g_s.is_none() {
                return Err(field(
                    "flow_ref_g_s",
                    "missing: a flow term (c3) needs the flow its plan is made at".into(),
                ));
            }
        }
        Ok(())
    }

    /// Reads and checks a calibration file.
    pub fn load(path: &Path) -> Result<OweCalibration, OweError> {
        let text = std::fs::read_to_string(path).map_err(|source| OweError::Io {
            path: path.to_owned(),
            source,
        })?;
        OweCalibration::parse(path, &text)
    }

    /// Parses and checks a calibration file's text (`path` names it in errors): what
    /// [`OweCalibration::load`] does once the file is read.
    pub fn parse(path: &Path, text: &str) -> Result<OweCalibration, OweError> {
        let cal: OweCalibration = toml::from_str(text).map_err(|e| OweError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        cal.validate(path)?;
        Ok(cal)
    }

    /// The calibration as its file's TOML, the format tag the one it is written with
    /// ([`OweCalibration::written_format`]: `robocap-owe/1` without a flow term).
    pub fn to_toml(&self) -> Result<String, toml::ser::Error> {
        if self.format == self.written_format() {
            toml::to_string(self)
        } else {
            let mut c = self.clone();
            c.format = self.written_format().into();
            toml::to_string(&c)
        }
    }

    /// Writes the calibration as TOML (format tag as [`OweCalibration::to_toml`]).
    pub fn save(&self, path: &Path) -> Result<(), OweError> {
        let text = self.to_toml().map_err(|e| OweError::Parse {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        crate::output::write_atomic(path, text).map_err(|source| OweError::Io {
            path: path.to_owned(),
            source,
        })
    }
}

/// Checks a `[provenance]` table's values; the error names the key.
fn validate_provenance(p: &Provenance) -> Result<(), (&'static str, String)> {
    if p.controller.is_empty() {
        return Err(("provenance.controller", "is empty".into()));
    }
    if let Some(sha) = &p.pwp_sha256 {
        if !(sha.len() == 64 && sha.bytes().all(|b| b.is_ascii_hexdigit())) {
            return Err((
                "provenance.pwp_sha256",
                format!("`{sha}` is not 64 hexadecimal digits"),
            ));
        }
    }
    for (name, v) in [
        ("provenance.forward_deg_s", p.forward_deg_s),
        ("provenance.back_deg_s", p.back_deg_s),
        ("provenance.command_duration_s", p.command_duration_s),
    ] {
        if let Some(v) = v {
            if !(v.is_finite() && v > 0.0 && v <= MAX_GRAMS) {
                return Err((
                    name,
                    format!("{v} is not a positive number within {MAX_GRAMS}"),
                ));
            }
        }
    }
    if let Some([lo, hi]) = p.fill_g {
        let grams = |v: f64| v.is_finite() && (0.0..=MAX_GRAMS).contains(&v);
        if !(grams(lo) && grams(hi) && lo <= hi) {
            return Err((
                "provenance.fill_g",
                format!("[{lo}, {hi}] is not a range of grams within [0, {MAX_GRAMS}]"),
            ));
        }
    }
    Ok(())
}

/// `<dir>/owe-<substance>.toml`.
pub fn calibration_path(dir: &Path, substance: &str) -> PathBuf {
    dir.join(format!("owe-{substance}.toml"))
}

/// Loads the calibration of `substance` from `dir`.
pub fn load_for(dir: &Path, substance: &str) -> Result<OweCalibration, OweError> {
    let path = calibration_path(dir, substance);
    if !path.exists() {
        return Err(OweError::Missing {
            substance: substance.into(),
            looked: path.display().to_string(),
        });
    }
    let cal = OweCalibration::load(&path)?;
    if cal.substance != substance {
        return Err(OweError::Field {
            path,
            field: "substance",
            message: format!("says `{}`, the file name says `{substance}`", cal.substance),
        });
    }
    Ok(cal)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn authors_water() -> OweCalibration {
        let mut c = OweCalibration::new("water", [5.1841583, 0.49093983, -0.00267289]);
        c.fit_range_g = Some([30.0, 100.0]);
        c
    }

    #[test]
    fn the_stop_weight_plus_its_overpour_is_the_target() {
        let cal = authors_water();
        for target in [40.0, 75.0, 100.0, 125.0] {
            let plan = cal.plan(target).unwrap();
            let total = plan.stop_weight_g + cal.overpour_g(plan.stop_weight_g);
            assert!((total - target).abs() < 1e-9, "{target}: {plan:?}");
            assert!((0.0..=2.0 * target).contains(&plan.stop_weight_g));
        }
        // Water at 100 g: the authors' rig rotated back at 73.2 g (the other root, 485 g, is
        // out of range).
        let x = cal.plan(100.0).unwrap().stop_weight_g;
        assert!((x - 73.2).abs() < 0.1, "{x}");
    }

    #[test]
    fn the_margin_lowers_the_stop_weight_and_extrapolation_is_flagged() {
        let mut cal = authors_water();
        let plain = cal.plan(100.0).unwrap().stop_weight_g;
        cal.extra_margin_g = 3.1;
        assert!((cal.plan(100.0).unwrap().stop_weight_g - (plain - 3.1)).abs() < 1e-9);
        // 30 g: stop weight ~17 g, below the fitted 30-100 g but within 30 - 17.5 g: used.
        let near = cal.plan(30.0).unwrap();
        assert!(near.extrapolated && near.stop_weight_g < 30.0, "{near:?}");
        assert!(!cal.plan(100.0).unwrap().extrapolated);
        // 200 g needs a stop weight far past 100 + 17.5 g: refused, saying what to do.
        let e = cal.plan(200.0).unwrap_err().to_string();
        assert!(e.contains("outside") && e.contains("refit"), "{e}");
        // A polynomial without a recorded range is used anywhere it has a root.
        cal.fit_range_g = None;
        assert!(cal.plan(200.0).is_ok());
    }

    #[test]
    fn linear_and_impossible_polynomials() {
        let lin = OweCalibration::new("rice", [2.0, 0.25, 0.0]);
        assert!((lin.plan(102.0).unwrap().stop_weight_g - 80.0).abs() < 1e-9);
        // A negative overpour (the estimate runs ahead): the stop weight exceeds the target.
        let ahead = OweCalibration::new("lentils", [-20.0, 0.0, 0.0]);
        assert!((ahead.plan(100.0).unwrap().stop_weight_g - 120.0).abs() < 1e-9);
        // Overpour bigger than any target: no stop weight at all.
        let hopeless = OweCalibration::new("x", [500.0, 0.0, 0.0]);
        let e = hopeless.plan(100.0).unwrap_err().to_string();
        assert!(e.contains("no stop weight") && e.contains("100"), "{e}");
        assert!(lin.plan(f64::NAN).is_err());
    }

    #[test]
    fn files_round_trip_keep_unknown_keys_and_name_bad_fields() {
        let dir = tempfile::tempdir().unwrap();
        let mut cal = authors_water();
        cal.extra.insert("pours".into(), toml::Value::Integer(40));
        let path = calibration_path(dir.path(), "water");
        cal.save(&path).unwrap();
        assert_eq!(load_for(dir.path(), "water").unwrap(), cal);

        std::fs::write(
            &path,
            "format = \"robocap-owe/1\"\nsubstance = \"water\"\nc0 = 1\nc1 = 0.1\n",
        )
        .unwrap();
        let e = load_for(dir.path(), "water").unwrap_err().to_string();
        assert!(e.contains("owe-water.toml") && e.contains("c2"), "{e}");

        std::fs::write(
            &path,
            toml::to_string(&OweCalibration::new("oil", [0.0; 3])).unwrap(),
        )
        .unwrap();
        let e = load_for(dir.path(), "water").unwrap_err().to_string();
        assert!(e.contains("substance") && e.contains("oil"), "{e}");

        let e = load_for(dir.path(), "rice").unwrap_err().to_string();
        assert!(e.contains("owe-rice.toml"), "{e}");

        // Issue 15.3: numbers out of range are refused at load, naming the field.
        let head = "format = \"robocap-owe/1\"\nsubstance = \"water\"\n";
        for (body, key) in [
            ("c0 = 1e300\nc1 = 0\nc2 = 0\n", "c0"),
            ("c0 = 1\nc1 = 0\nc2 = -1e300\n", "c2"),
            (
                "c0 = 1\nc1 = 0\nc2 = 0\nextra_margin_g = 1e300\n",
                "extra_margin_g",
            ),
            (
                "c0 = 1\nc1 = 0\nc2 = 0\nfit_range_g = [-1e308, 1e308]\n",
                "fit_range_g",
            ),
        ] {
            std::fs::write(&path, format!("{head}{body}")).unwrap();
            let e = load_for(dir.path(), "water").unwrap_err().to_string();
            assert!(
                e.contains("owe-water.toml") && e.contains(key),
                "{body}: {e}"
            );
        }
    }

    #[test]
    fn every_shipped_robocap_owe_1_file_loads_unchanged_and_writes_back_as_1() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration");
        let mut seen = 0;
        // The authors' polynomials (the virtual rig's and the modelled ones have flow terms).
        for dir in [root.clone()] {
            for s in ["water", "vinegar", "oil", "rice", "lentils"] {
                let cal = load_for(&dir, s).unwrap();
                assert_eq!(cal.format, FORMAT);
                assert_eq!(
                    (cal.c3, cal.flow_ref_g_s, cal.flow_range_g_s),
                    (0.0, None, None)
                );
                assert!(!cal.has_flow() && cal.written_format() == FORMAT);
                // Written back: the same keys, no flow term, the same plans.
                let text = cal.to_toml().unwrap();
                assert!(text.contains("format = \"robocap-owe/1\"") && !text.contains("c3"));
                let back: OweCalibration = toml::from_str(&text).unwrap();
                assert_eq!(back, cal);
                let plan = cal.plan(100.0).unwrap();
                assert_eq!(cal.stop_weight_at(100.0, 37.0), Some(plan.stop_weight_g));
                seen += 1;
            }
        }
        assert_eq!(seen, 5);
    }

    #[test]
    fn every_shipped_calibration_says_what_it_was_fitted_for_and_round_trips() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("calibration");
        for (dir, controller) in [
            (root.clone(), "authors"),
            (root.join("sim"), "robocap"),
            (root.join("pp-cup-modelled"), "robocap"),
        ] {
            for s in ["water", "vinegar", "oil", "rice", "lentils"] {
                let cal = load_for(&dir, s).unwrap();
                let p = cal.provenance.as_ref().unwrap_or_else(|| {
                    panic!("{}/owe-{s}.toml has no [provenance]", dir.display())
                });
                assert_eq!(p.controller, controller, "{}/{s}", dir.display());
                assert_eq!(p.container.as_deref(), Some("pp"));
                if controller == "robocap" {
                    assert!(p.pwp_sha256.is_some() && p.back_deg_s == Some(30.0));
                }
                let text = cal.to_toml().unwrap();
                assert!(!text.contains("/tmp/"), "a machine path in {s}: {text}");
                let back: OweCalibration = toml::from_str(&text).unwrap();
                assert_eq!(back, cal);
            }
        }
    }

    #[test]
    fn a_flow_term_round_trips_as_robocap_owe_2_and_is_checked_at_load() {
        let dir = tempfile::tempdir().unwrap();
        let mut cal = OweCalibration::new("rice", [-2.6, -0.85, 0.0059]).with_flow(
            0.35,
            80.0,
            Some([60.0, 95.0]),
        );
        cal.fit_range_g = Some([30.0, 130.0]);
        cal.extra.insert("pours".into(), toml::Value::Integer(55));
        assert_eq!(cal.format, FORMAT_FLOW);
        let path = calibration_path(dir.path(), "rice");
        cal.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("format = \"robocap-owe/2\"") && text.contains("c3 = 0.35"));
        assert_eq!(load_for(dir.path(), "rice").unwrap(), cal);
        // The plan is the stop weight at the reference flow; a higher flow lowers it.
        let plan = cal.plan(100.0).unwrap();
        assert_eq!(cal.stop_weight_at(100.0, 80.0), Some(plan.stop_weight_g));
        let x = plan.stop_weight_g;
        assert!((x + cal.overpour_at_g(x, 80.0) - 100.0).abs() < 1e-9);
        assert!((plan.expected_overpour_g - cal.overpour_at_g(x, 80.0)).abs() < 1e-12);
        assert!(cal.stop_weight_at(100.0, 95.0).unwrap() < x);
        assert!(cal.stop_weight_at(100.0, 60.0).unwrap() > x);

        // A calibration whose flow term is 0 is written as robocap-owe/1, whatever it said.
        let mut flat = cal.clone();
        flat.c3 = 0.0;
        flat.save(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("format = \"robocap-owe/1\"") && !text.contains("c3 ="));
        assert_eq!(load_for(dir.path(), "rice").unwrap().format, FORMAT);

        let head = "substance = \"rice\"\nc0 = 1\nc1 = 0\nc2 = 0\n";
        for (body, key) in [
            ("format = \"robocap-owe/1\"\nc3 = 0.3\nflow_ref_g_s = 50\n", "c3"),
            ("format = \"robocap-owe/2\"\nc3 = 0.3\n", "flow_ref_g_s"),
            ("format = \"robocap-owe/2\"\nc3 = 1e4\nflow_ref_g_s = 50\n", "c3"),
            ("format = \"robocap-owe/2\"\nc3 = nan\nflow_ref_g_s = 50\n", "c3"),
            ("format = \"robocap-owe/2\"\nc3 = 0.3\nflow_ref_g_s = -1\n", "flow_ref_g_s"),
            ("format = \"robocap-owe/2\"\nc3 = 0.3\nflow_ref_g_s = 2e4\n", "flow_ref_g_s"),
            (
                "format = \"robocap-owe/2\"\nc3 = 0.3\nflow_ref_g_s = 50\nflow_range_g_s = [60, 40]\n",
                "flow_range_g_s",
            ),
            (
                "format = \"robocap-owe/2\"\nc3 = 0.3\nflow_ref_g_s = 50\nflow_range_g_s = [0, inf]\n",
                "flow_range_g_s",
            ),
            ("format = \"robocap-owe/3\"\n", "format"),
        ] {
            std::fs::write(&path, format!("{body}{head}")).unwrap();
            let e = load_for(dir.path(), "rice").unwrap_err().to_string();
            assert!(
                e.contains("owe-rice.toml") && e.contains(key),
                "{body}: {e}"
            );
        }
        // A /2 file with no flow term loads (and would be written back as /1).
        std::fs::write(&path, format!("format = \"robocap-owe/2\"\n{head}")).unwrap();
        let c = load_for(dir.path(), "rice").unwrap();
        assert_eq!((c.c3, c.written_format()), (0.0, FORMAT));
    }
}
