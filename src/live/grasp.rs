//! One live grasp for classification: open the gripper if it is not open, close it while both
//! jaws' Teensys are read, classify the closing, and keep it as a `grasp` trial.
//!
//! ```text
//!  teensy reader ×2 ─ rtrb ─▶ this thread: pairs the k-th sample of each jaw after the close
//!                                          command into frame k, 200 frames = the closing
//!  xArm client (this thread): gripper open, wait, close (register 124, Modbus RTU)
//! ```
//!
//! The closing is what the classifier was trained on: `simulate_grasp` records the 200 samples
//! from the moment the gripper starts closing from fully open, so here frame 0 is each jaw's
//! first sample received after the close command was acknowledged. The boards run free: the
//! two samples of a frame lie within one sample period (10 ms) of each other, as in the
//! recordings the classifier reads. The classifier runs here, off the control thread: it is
//! not part of a pour's 10 ms tick (docs/classify.md has its forward time).
//!
//! The gripper stays closed afterwards, holding the container, so that a pour can follow
//! (`robocap pour --substance auto`).

use super::session::{open_dataset, Devices};
use crate::classify::ClassifierPredictor;
use crate::dataset::{Capacitance, Trial, TrialKind, TrialMeta};
use crate::io::arm::XarmClient;
use crate::io::teensy_reader::{spawn_teensy_reader, TeensyReaderConfig, TeensyReaderReport};
use anyhow::{bail, Context, Result};
use robocap_controller::{JawSample, JAW_ELECTRODES};
use robocap_rt::now_ns;
use serde::Serialize;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Samples buffered per jaw: more than a closing and its margin.
const JAW_RING: usize = 1024;

/// Everything a grasp needs.
#[derive(Debug, Clone)]
pub struct GraspSetup {
    /// The Teensys and the arm (the scale is not used).
    pub devices: Devices,
    /// The classifier's weights (the card beside them).
    pub model: PathBuf,
    /// Opening the gripper is brought to before closing, mm (the xArm gripper's widest: 85).
    pub open_mm: f32,
    /// The closing's target, mm (0: the gripper closes until its force limit stops it).
    pub close_mm: f32,
    /// Longest wait for the gripper to open, s.
    pub open_timeout_s: f64,
    /// Longest wait for a jaw's samples beyond the closing's own length, s.
    pub sample_timeout_s: f64,
    /// Folder of the grasp dataset (`robocap-dataset/1`, kind grasp; created if missing).
    pub out_dir: PathBuf,
}

impl GraspSetup {
    /// A setup with the defaults for `devices`, `model` and `out_dir`.
    pub fn new(devices: Devices, model: PathBuf, out_dir: PathBuf) -> Self {
        GraspSetup {
            devices,
            model,
            open_mm: crate::io::arm::GRIPPER_MAX_OPENING_MM,
            close_mm: 0.0,
            open_timeout_s: 4.0,
            sample_timeout_s: 1.0,
            out_dir,
        }
    }
}

/// What the grasp is, as far as the user knows.
#[derive(Debug, Clone, Default)]
pub struct GraspJob {
    /// Trial id (default `grasp-<unix seconds>`).
    pub id: Option<String>,
    /// The container and substance really gripped, when known (a lab recording a labelled
    /// set); the trial's labels are then these, otherwise the prediction's, marked as such.
    pub container: Option<String>,
    /// The substance really in it, when known (see `container`).
    pub substance: Option<String>,
}

/// One candidate of the classification.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GraspCandidate {
    /// The container class, as named on the classifier's card.
    pub container: String,
    /// The substance class, as named on the classifier's card.
    pub substance: String,
    /// The classifier's probability of this (container, substance) pair, in [0, 1].
    pub probability: f64,
}

/// What a grasp found and kept.
#[derive(Debug, Clone, Serialize)]
pub struct GraspReport {
    /// The most probable combinations, most probable first.
    pub top: Vec<GraspCandidate>,
    /// Probability of the most probable substance, summed over containers.
    pub substance_probability: f64,
    /// The most probable substance (summed over containers).
    pub substance: String,
    /// The most probable container (summed over substances).
    pub container: String,
    /// Probability of the most probable container, summed over substances.
    pub container_probability: f64,
    /// Where the trial went.
    pub trial_dir: PathBuf,
    /// Opening the closing started from, mm.
    pub start_opening_mm: f32,
    /// The Teensy readers' counters.
    pub teensy: Vec<TeensyReaderReport>,
}

/// Runs one grasp; see the module documentation. `interrupt` (Ctrl-C) ends the wait for
/// samples early with an error; the gripper is left where it is.
pub fn run_grasp(
    setup: &GraspSetup,
    job: &GraspJob,
    interrupt: &AtomicBool,
) -> Result<GraspReport> {
    let mut predictor = ClassifierPredictor::load(&setup.model)
        .with_context(|| format!("loading the classifier {}", setup.model.display()))?;
    let samples = predictor.samples();
    let id = job.id.clone().unwrap_or_else(default_id);
    let mut writer = open_dataset(&setup.out_dir, TrialKind::Grasp)?;
    if writer.contains(&id) {
        bail!(
            "{} already holds a trial `{id}`; choose another id",
            setup.out_dir.display()
        );
    }

    let arm = setup.devices.arm;
    let mut client = XarmClient::connect(arm.command_addr, arm.io_timeout)?;
    client.prepare_gripper()?;

    let stop = Arc::new(AtomicBool::new(false));
    let mut rings = Vec::new();
    let mut readers = Vec::new();
    for (jaw, path) in setup.devices.teensy.iter().enumerate() {
        let (tx, rx) = rtrb::RingBuffer::<JawSample>::new(JAW_RING);
        let mut cfg = TeensyReaderConfig::new(jaw as u8, path.clone());
        cfg.format = setup.devices.teensy_format;
        readers.push(spawn_teensy_reader(cfg, tx, stop.clone())?);
        rings.push(rx);
    }
    let closing = open_then_close(setup, &mut client, &mut rings, samples, interrupt);
    stop.store(true, Ordering::Release);
    let teensy: Vec<TeensyReaderReport> = readers.into_iter().map(|r| r.stop_and_join()).collect();
    let (start_opening_mm, counts) = closing?;

    robocap_rt::flush_denormals();
    let classification = predictor
        .classify(&counts)
        .map_err(|e| anyhow::anyhow!("classifying the closing: {e}"))?;
    let top: Vec<GraspCandidate> = classification
        .top(5)
        .iter()
        .map(|c| GraspCandidate {
            container: classification.container_name(c).to_owned(),
            substance: classification.substance_name(c).to_owned(),
            probability: f64::from(c.probability),
        })
        .collect();
    let classes = classification.classes();
    let argmax = |p: &[f32]| {
        p.iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))
            .map_or((0, 0.0), |(i, v)| (i, f64::from(*v)))
    };
    let (s, substance_probability) = argmax(classification.substance_probabilities());
    let (c, container_probability) = argmax(classification.container_probabilities());
    let substance = classes.substances[s].clone();
    let container = classes.containers[c].clone();

    let trial = grasp_trial(&id, job, &counts, &top, &setup.model, start_opening_mm);
    writer.write_trial(&trial)?;
    Ok(GraspReport {
        top,
        substance_probability,
        substance,
        container,
        container_probability,
        trial_dir: writer.root().join("trials").join(&id),
        start_opening_mm,
        teensy,
    })
}

/// Opens the gripper if needed, closes it and pairs the jaws' samples into the closing's
/// frames; returns the opening the closing started from and the frames.
fn open_then_close(
    setup: &GraspSetup,
    client: &mut XarmClient,
    rings: &mut [rtrb::Consumer<JawSample>],
    samples: usize,
    interrupt: &AtomicBool,
) -> Result<(f32, Vec<[f32; 10]>)> {
    let mut opening = client.gripper_opening_mm()?;
    if opening < setup.open_mm - 1.0 {
        client.gripper_set_opening_mm(setup.open_mm)?;
        let until = now_ns() + (setup.open_timeout_s * 1e9) as u64;
        while opening < setup.open_mm - 1.0 {
            if now_ns() > until {
                bail!(
                    "the gripper did not open: {opening:.1} mm after {} s (asked for {} mm)",
                    setup.open_timeout_s,
                    setup.open_mm
                );
            }
            std::thread::sleep(Duration::from_millis(50));
            opening = client.gripper_opening_mm()?;
        }
    }
    // What arrived before the close command is not part of the closing.
    for ring in rings.iter_mut() {
        while ring.pop().is_ok() {}
    }
    client.gripper_set_opening_mm(setup.close_mm)?;
    let closing_started = now_ns();
    let mut per_jaw: [Vec<[u16; JAW_ELECTRODES]>; 2] =
        [Vec::with_capacity(samples), Vec::with_capacity(samples)];
    let deadline =
        closing_started + ((samples as f64 / 100.0 + setup.sample_timeout_s) * 1e9) as u64;
    while per_jaw.iter().any(|j| j.len() < samples) {
        if interrupt.load(Ordering::Relaxed) {
            bail!("interrupted while the gripper closed");
        }
        if now_ns() > deadline {
            let got: Vec<usize> = per_jaw.iter().map(Vec::len).collect();
            bail!(
                "the Teensys sent {} and {} samples within {:.1} s of the close command, {samples} needed",
                got[0],
                got[1],
                (deadline - closing_started) as f64 * 1e-9
            );
        }
        for (jaw, ring) in rings.iter_mut().enumerate() {
            while let Ok(s) = ring.pop() {
                if s.received_ns >= closing_started && per_jaw[jaw].len() < samples {
                    per_jaw[jaw].push(s.counts);
                }
            }
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let frames = (0..samples)
        .map(|k| {
            let mut f = [0.0f32; 10];
            for (jaw, rows) in per_jaw.iter().enumerate() {
                for (e, c) in rows[k].iter().enumerate() {
                    f[jaw * JAW_ELECTRODES + e] = f32::from(*c);
                }
            }
            f
        })
        .collect();
    Ok((opening, frames))
}

/// The closing as a `grasp` trial: labels given by the user, else the prediction's (marked
/// `label_source = "predicted"` so that a trainer can leave such trials out).
fn grasp_trial(
    id: &str,
    job: &GraspJob,
    counts: &[[f32; 10]],
    top: &[GraspCandidate],
    model: &Path,
    start_opening_mm: f32,
) -> Trial {
    let best = &top[0];
    let given = job.container.is_some() && job.substance.is_some();
    let container = job
        .container
        .clone()
        .unwrap_or_else(|| best.container.clone());
    let substance = job
        .substance
        .clone()
        .unwrap_or_else(|| best.substance.clone());
    let mut meta = TrialMeta::new(substance, container);
    if let serde_json::Value::Object(map) = json!({
        "label_source": if given { "given" } else { "predicted" },
        "classifier": model.display().to_string(),
        "prediction": top,
        "start_opening_mm": start_opening_mm,
    }) {
        meta.extra = map;
    }
    let t_s = (0..counts.len()).map(|k| k as f64 / 100.0).collect();
    Trial {
        id: id.to_owned(),
        meta,
        capacitance: Capacitance::new(t_s, counts.to_vec()),
        weight: None,
        arm: None,
    }
}

fn default_id() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    format!("grasp-{secs}")
}

/// Why a pour after a grasp does not go ahead.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// The classifier is not sure enough of the substance.
    #[error(
        "not pouring: the classifier is unsure of the substance ({substance} at {:.1} %, at least {:.1} % needed); name it with --substance",
        100.0 * probability,
        100.0 * min_probability
    )]
    Unsure {
        /// The most probable substance.
        substance: String,
        /// Its probability, summed over containers, in [0, 1].
        probability: f64,
        /// The least probability a pour acts on (`[classify] min_probability`).
        min_probability: f64,
    },
    /// The classifier names a substance the PWP was not trained on.
    #[error(
        "not pouring: the classifier names {substance} ({:.1} %), which the PWP was not trained on (it knows {})",
        100.0 * probability,
        known.join(", ")
    )]
    Unknown {
        /// The most probable substance.
        substance: String,
        /// Its probability, summed over containers, in [0, 1].
        probability: f64,
        /// The substances the PWP's card lists.
        known: Vec<String>,
    },
}

/// The substance a pour may act on after `report`: the classifier's most probable substance
/// if its probability (summed over containers) reaches `min_probability` and the PWP knows it
/// (`known`, its card's substances).
pub fn substance_to_pour(
    report: &GraspReport,
    known: &[String],
    min_probability: f64,
) -> Result<String, Refusal> {
    if report.substance_probability < min_probability {
        return Err(Refusal::Unsure {
            substance: report.substance.clone(),
            probability: report.substance_probability,
            min_probability,
        });
    }
    if !known.contains(&report.substance) {
        return Err(Refusal::Unknown {
            substance: report.substance.clone(),
            probability: report.substance_probability,
            known: known.to_vec(),
        });
    }
    Ok(report.substance.clone())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn report(substance: &str, p: f64) -> GraspReport {
        GraspReport {
            top: Vec::new(),
            substance_probability: p,
            substance: substance.into(),
            container: "pp".into(),
            container_probability: 0.99,
            trial_dir: PathBuf::new(),
            start_opening_mm: 90.0,
            teensy: Vec::new(),
        }
    }

    #[test]
    fn a_pour_follows_only_a_sure_classification_of_a_substance_the_pwp_knows() {
        let known = ["water".to_owned(), "rice".to_owned()];
        assert_eq!(
            substance_to_pour(&report("rice", 0.95), &known, 0.9).unwrap(),
            "rice"
        );
        let unsure = substance_to_pour(&report("rice", 0.62), &known, 0.9).unwrap_err();
        assert!(matches!(unsure, Refusal::Unsure { .. }));
        assert!(unsure.to_string().contains("62.0 %"), "{unsure}");
        let unknown = substance_to_pour(&report("honey", 0.99), &known, 0.9).unwrap_err();
        assert!(matches!(unknown, Refusal::Unknown { .. }));
        assert!(unknown.to_string().contains("water, rice"), "{unknown}");
    }
}
