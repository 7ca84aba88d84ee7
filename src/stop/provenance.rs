//! What an overpour calibration was fitted for, and whether a pour's setup is that.
//!
//! An overpour polynomial holds for one PWP (its estimate is the polynomial's `x`), one
//! rotate-back speed (how fast the flow is cut), one forward speed and command duration (how
//! far the wrist runs past the decision), one container and a range of fills (how the content
//! leaves). Used with another of any of these it pours wrong without a sign: the authors'
//! polynomials, fitted for their control script, pour 20-35 g short with this controller.
//!
//! So every pour records the parts of its setup that matter ([`PourConditions`], `meta.json`'s
//! `setup` key, beside `container` and `fill_g`), `robocap-train owe` writes what the pours it
//! fitted agree on into the calibration's `[provenance]` table ([`Provenance`]), and
//! `robocap pour` compares that table with its own setup before the arm moves
//! ([`Provenance::differences`]), refusing on any difference unless told to override.
//!
//! ```toml
//! [provenance]
//! controller = "robocap"          # or "authors": the paper's control script
//! pwp_sha256 = "641d32..."        # the PWP whose estimate the stops were decided on
//! forward_deg_s = 9.0
//! back_deg_s = 30.0
//! command_duration_s = 0.1
//! container = "pp"
//! fill_g = [150.0, 150.0]         # the fills of the pours fitted
//! rig = "bench 2, xArm 7 #1234"   # [rig] name of the robocap.toml it was collected with
//! dataset = "owe-water"           # the collection's folder name (no machine path)
//! ```
//!
//! A part left out is not checked (a modelled calibration has no rig); a calibration without a
//! `[provenance]` table says nothing of what it is for and is refused like a difference.

use crate::dataset::Trial;
use robocap_controller::ControlConfig;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::fmt;
use std::path::Path;

/// `controller` of a calibration fitted with robocap's controller.
pub const ROBOCAP_CONTROLLER: &str = "robocap";
/// `controller` of the authors' polynomials (their control script, its speeds and margins).
pub const AUTHORS_CONTROLLER: &str = "authors";

/// How far outside its fitted fills a fill still counts as one of them, grams: a weighed
/// refill is within a few grams of the fill asked for.
pub const FILL_TOLERANCE_G: f64 = 5.0;

/// Key of [`PourConditions`] in a trial's `meta.json`.
pub const SETUP_KEY: &str = "setup";

/// The rig name of the in-process virtual rig (`robocap pour` without `--config`).
pub const VIRTUAL_RIG_NAME: &str = "robocap virtual rig";

/// The parts of one pour's setup that its overpour depends on (besides the container and the
/// fill, which every trial's `meta.json` has already).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PourConditions {
    /// sha256 of the PWP's weight file (hex).
    pub pwp_sha256: String,
    /// Forward tilt speed, deg/s.
    pub forward_deg_s: f64,
    /// Rotate-back speed, deg/s.
    pub back_deg_s: f64,
    /// Duration each velocity command carries, s.
    pub command_duration_s: f64,
    /// The rig's name (robocap.toml `[rig] name`), if it has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig: Option<String>,
}

impl PourConditions {
    /// The conditions of a pour with the PWP whose weights hash to `pwp_sha256`, under
    /// `control`, on `rig`.
    pub fn new(pwp_sha256: String, control: &ControlConfig, rig: Option<String>) -> Self {
        PourConditions {
            pwp_sha256,
            forward_deg_s: control.forward_deg_s,
            back_deg_s: control.back_deg_s,
            command_duration_s: control.command_duration_s,
            rig,
        }
    }

    /// The conditions recorded in a trial's `meta.json`, if it has them.
    pub fn of_trial(trial: &Trial) -> Option<PourConditions> {
        trial
            .meta
            .extra
            .get(SETUP_KEY)
            .and_then(|v| serde_json::from_value(v.clone()).ok())
    }

    /// As a JSON value for `meta.json`'s [`SETUP_KEY`].
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::to_value(self).unwrap_or_default()
    }
}

/// sha256 (hex) of a file's bytes: how a calibration names the PWP it belongs to.
pub fn file_sha256(path: &Path) -> std::io::Result<String> {
    let bytes = std::fs::read(path)?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// The sha256 that names a PWP in provenance: its weight file's, or for a model converted to
/// half-size weights (`robocap-train convert`, card `metrics.converted_from_sha256`) the file
/// it was converted from, whose estimates it keeps within 0.01 g (docs/benchmarks.md): an
/// overpour fitted with one holds for the other.
pub fn pwp_identity(weights: &Path, card: &crate::pwp::PwpCard) -> std::io::Result<String> {
    match card
        .metrics
        .get("converted_from_sha256")
        .and_then(|v| v.as_str())
    {
        Some(source) => Ok(source.to_owned()),
        None => file_sha256(weights),
    }
}

/// A calibration's `[provenance]`: what it was fitted for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Provenance {
    /// Whose controller decided the fitted pours: [`ROBOCAP_CONTROLLER`] or
    /// [`AUTHORS_CONTROLLER`].
    pub controller: String,
    /// sha256 of the PWP the stops were decided on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pwp_sha256: Option<String>,
    /// Forward tilt speed, deg/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forward_deg_s: Option<f64>,
    /// Rotate-back speed, deg/s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub back_deg_s: Option<f64>,
    /// Duration of each velocity command, s.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_duration_s: Option<f64>,
    /// The container poured from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub container: Option<String>,
    /// Least and greatest fill of the pours fitted, grams.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fill_g: Option<[f64; 2]>,
    /// The rig the pours were made on (free text, robocap.toml `[rig] name`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rig: Option<String>,
    /// The dataset's name (its folder's, never a machine path).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dataset: Option<String>,
}

/// Why the pours of a fit do not make one provenance.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("trial {trial}: {message}")]
pub struct MixedPours {
    /// The first trial that disagrees with those before it.
    pub trial: String,
    /// What it disagrees on.
    pub message: String,
}

impl Provenance {
    /// What the `trials` (the pours one calibration is fitted on) agree on: the same
    /// conditions, the same container, and their range of fills. Trials without recorded
    /// conditions leave those parts out. Fails naming the first trial that differs.
    pub fn of_pours(trials: &[&Trial], dataset: Option<String>) -> Result<Provenance, MixedPours> {
        let mut out = Provenance {
            controller: ROBOCAP_CONTROLLER.into(),
            pwp_sha256: None,
            forward_deg_s: None,
            back_deg_s: None,
            command_duration_s: None,
            container: None,
            fill_g: None,
            rig: None,
            dataset,
        };
        let mut first: Option<(&str, Option<PourConditions>)> = None;
        for t in trials {
            let conditions = PourConditions::of_trial(t);
            match &first {
                None => {
                    if let Some(c) = &conditions {
                        out.pwp_sha256 = Some(c.pwp_sha256.clone());
                        out.forward_deg_s = Some(c.forward_deg_s);
                        out.back_deg_s = Some(c.back_deg_s);
                        out.command_duration_s = Some(c.command_duration_s);
                        out.rig = c.rig.clone();
                    }
                    out.container = Some(t.meta.container.clone());
                    first = Some((t.id.as_str(), conditions));
                }
                Some((first_id, first_conditions)) => {
                    let mixed = |message: String| MixedPours {
                        trial: t.id.clone(),
                        message,
                    };
                    if &conditions != first_conditions {
                        return Err(mixed(format!(
                            "its setup ({}) differs from {first_id}'s ({}); fit pours of one \
                             setup together",
                            describe(&conditions),
                            describe(first_conditions)
                        )));
                    }
                    if out.container.as_deref() != Some(t.meta.container.as_str()) {
                        return Err(mixed(format!(
                            "container `{}` differs from {first_id}'s `{}`",
                            t.meta.container,
                            out.container.as_deref().unwrap_or("")
                        )));
                    }
                }
            }
            if let Some(f) = t.meta.fill_g {
                out.fill_g = Some(match out.fill_g {
                    Some([lo, hi]) => [lo.min(f), hi.max(f)],
                    None => [f, f],
                });
            }
        }
        Ok(out)
    }

    /// How `conditions`, `container` and `fill_g` (unknown: `None`) differ from what this
    /// calibration was fitted for; empty when they match. Parts the provenance leaves out are
    /// not compared; an unknown fill is listed by [`Provenance::unchecked`].
    pub fn differences(
        &self,
        conditions: &PourConditions,
        container: &str,
        fill_g: Option<f64>,
    ) -> Vec<Difference> {
        let mut out = Vec::new();
        if self.controller != ROBOCAP_CONTROLLER {
            out.push(Difference {
                part: "controller",
                fitted: if self.controller == AUTHORS_CONTROLLER {
                    "the authors' control script (its own rotate-back speed and margins)".into()
                } else {
                    format!("`{}`", self.controller)
                },
                here: "robocap's controller".into(),
            });
        }
        if let Some(sha) = &self.pwp_sha256 {
            if !sha.eq_ignore_ascii_case(&conditions.pwp_sha256) {
                out.push(Difference {
                    part: "PWP",
                    fitted: format!("sha256 {}", short(sha)),
                    here: format!("sha256 {}", short(&conditions.pwp_sha256)),
                });
            }
        }
        for (part, fitted, here, unit) in [
            (
                "forward speed",
                self.forward_deg_s,
                conditions.forward_deg_s,
                "deg/s",
            ),
            (
                "rotate-back speed",
                self.back_deg_s,
                conditions.back_deg_s,
                "deg/s",
            ),
            (
                "command duration",
                self.command_duration_s,
                conditions.command_duration_s,
                "s",
            ),
        ] {
            if let Some(fitted) = fitted {
                if (fitted - here).abs() > 1e-6 * fitted.abs().max(1.0) {
                    out.push(Difference {
                        part,
                        fitted: format!("{fitted} {unit}"),
                        here: format!("{here} {unit}"),
                    });
                }
            }
        }
        if let Some(c) = &self.container {
            if c != container {
                out.push(Difference {
                    part: "container",
                    fitted: format!("`{c}`"),
                    here: format!("`{container}`"),
                });
            }
        }
        if let (Some([lo, hi]), Some(f)) = (self.fill_g, fill_g) {
            if f < lo - FILL_TOLERANCE_G || f > hi + FILL_TOLERANCE_G {
                out.push(Difference {
                    part: "fill",
                    fitted: fill_range(lo, hi),
                    here: format!("{f} g"),
                });
            }
        }
        if let (Some(r), Some(here)) = (&self.rig, &conditions.rig) {
            if r != here {
                out.push(Difference {
                    part: "rig",
                    fitted: format!("`{r}`"),
                    here: format!("`{here}`"),
                });
            }
        }
        out
    }

    /// Parts that could not be compared because the setup does not know them (the fill, when
    /// the pour was not told it).
    pub fn unchecked(&self, fill_g: Option<f64>) -> Vec<String> {
        match (self.fill_g, fill_g) {
            (Some([lo, hi]), None) => vec![format!(
                "fill (fitted on {}; pass --fill to check it)",
                fill_range(lo, hi)
            )],
            _ => Vec::new(),
        }
    }
}

fn fill_range(lo: f64, hi: f64) -> String {
    if lo == hi {
        format!("{lo} g")
    } else {
        format!("{lo}-{hi} g")
    }
}

fn short(sha: &str) -> &str {
    sha.get(..12).unwrap_or(sha)
}

fn describe(c: &Option<PourConditions>) -> String {
    match c {
        None => "not recorded".into(),
        Some(c) => format!(
            "PWP {}, forward {} deg/s, back {} deg/s, commands {} s{}",
            short(&c.pwp_sha256),
            c.forward_deg_s,
            c.back_deg_s,
            c.command_duration_s,
            c.rig
                .as_deref()
                .map_or(String::new(), |r| format!(", rig `{r}`"))
        ),
    }
}

/// One part of a setup that differs from what a calibration was fitted for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Difference {
    /// Which part: `PWP`, `rotate-back speed`, `container`, ...
    pub part: &'static str,
    /// What the calibration was fitted for.
    pub fitted: String,
    /// What this setup has.
    pub here: String,
}

impl fmt::Display for Difference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: fitted for {}, this setup has {}",
            self.part, self.fitted, self.here
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fitted() -> Provenance {
        Provenance {
            controller: ROBOCAP_CONTROLLER.into(),
            pwp_sha256: Some("ab".repeat(32)),
            forward_deg_s: Some(9.0),
            back_deg_s: Some(30.0),
            command_duration_s: Some(0.1),
            container: Some("pp".into()),
            fill_g: Some([140.0, 160.0]),
            rig: Some("bench 2".into()),
            dataset: Some("owe-water".into()),
        }
    }

    fn here() -> PourConditions {
        PourConditions {
            pwp_sha256: "ab".repeat(32),
            forward_deg_s: 9.0,
            back_deg_s: 30.0,
            command_duration_s: 0.1,
            rig: Some("bench 2".into()),
        }
    }

    #[test]
    fn the_setup_it_was_fitted_for_matches_and_every_other_part_is_named() {
        let p = fitted();
        assert!(p.differences(&here(), "pp", Some(150.0)).is_empty());
        // Within the fill tolerance.
        assert!(p.differences(&here(), "pp", Some(164.0)).is_empty());
        let mut other = here();
        other.pwp_sha256 = "cd".repeat(32);
        other.back_deg_s = 20.0;
        other.rig = Some("bench 3".into());
        let d = p.differences(&other, "glass", Some(100.0));
        let parts: Vec<&str> = d.iter().map(|d| d.part).collect();
        assert_eq!(
            parts,
            ["PWP", "rotate-back speed", "container", "fill", "rig"]
        );
        assert_eq!(
            d[1].to_string(),
            "rotate-back speed: fitted for 30 deg/s, this setup has 20 deg/s"
        );
    }

    #[test]
    fn the_authors_polynomials_are_for_their_controller_and_an_unknown_fill_is_said() {
        let authors = Provenance {
            controller: AUTHORS_CONTROLLER.into(),
            pwp_sha256: None,
            forward_deg_s: None,
            back_deg_s: None,
            command_duration_s: None,
            container: Some("pp".into()),
            fill_g: Some([150.0, 150.0]),
            rig: None,
            dataset: None,
        };
        let d = authors.differences(&here(), "pp", None);
        assert_eq!(d.len(), 1);
        assert_eq!(d[0].part, "controller");
        assert_eq!(authors.unchecked(None).len(), 1);
        assert!(authors.unchecked(Some(150.0)).is_empty());
    }
}
