//! What decides rotate-back: the [`StopRule`] trait the tick calls, and what it reads and
//! answers.
//!
//! The tick owns the pour (frames, window, estimate, faults, the state machine); a rule owns
//! the decision. Per pour the tick calls, in order:
//!
//! 1. [`StopRule::warm`] before ticks, so that the rule's weights are in cache;
//! 2. [`StopRule::begin`] once, on the tick that starts the forward tilt, with the window
//!    before it (the cup at rest: what a rest-referenced PWP reads every later window against);
//! 3. [`StopRule::read`] for every frame completed while the wrist moves (Forward, Back,
//!    Aborting), with the 0.1 s window ending at that frame and the wrist's tilt: a PWP's
//!    output in the [`Reading`] goes into the estimate (in Forward) and into the records;
//! 4. [`StopRule::decide`] once per tick in Forward when nothing faulted, with the estimate,
//!    the grams extrapolated over a stalled delivery, the flow the estimate shows (its rise
//!    over the last 0.2 s) and the plan: rotate back now or not.
//!
//! The largest tilt, the time limit and every fault stay the tick's: a rule cannot keep the
//! wrist tilting past them. Every method runs on the control thread, so none may allocate,
//! lock or block.
//!
//! The rules themselves live with the models they run (robocap's `stop` module: the overpour
//! rule on the PWP, the behaviour-cloning policy): a new rule is a new type.

use crate::phase::{Phase, Reason};
use crate::plan::StopPlan;
use crate::WINDOW_LEN;

/// A 0.1 s window: [`crate::WINDOW_SAMPLES`] frames of [`crate::ELECTRODES`] counts, oldest
/// frame first, as `f32` (what a model reads).
pub type Window = [f32; WINDOW_LEN];

/// A PWP's output on one window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PwpOutput {
    /// Grams predicted to leave the container during the window.
    pub dw_g: f32,
    /// Delay from the window's start to when its flow reaches the scale, seconds.
    pub o_start_s: f32,
    /// Delay from the window's end to when its flow reaches the scale, seconds.
    pub o_end_s: f32,
}

impl PwpOutput {
    /// True when every field is finite (the control loop stops safely otherwise).
    pub fn is_finite(&self) -> bool {
        self.dw_g.is_finite() && self.o_start_s.is_finite() && self.o_end_s.is_finite()
    }
}

/// What a rule made of one window.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reading {
    /// The PWP's output, if the rule runs one: its grams are the estimate's increment.
    pub pwp: Option<PwpOutput>,
    /// The rule's model produced a non-finite number: the tick faults
    /// ([`crate::Fault::ModelNotFinite`]) and rotates back.
    pub not_finite: bool,
}

/// What the tick knows when it asks whether to rotate back.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StopQuery {
    /// The pour's plan (target, stop weight).
    pub plan: StopPlan,
    /// Grams poured since the forward tilt began, as estimated from the frames so far.
    pub estimate_g: f64,
    /// Grams the current flow pours over a stalled delivery's lag (0 normally): what the
    /// frames not yet delivered most likely hold.
    pub extrapolated_g: f64,
    /// The flow the controller sees, g/s: the estimate's rise over the last
    /// [`crate::FLOW_WINDOW_FRAMES`] frames (0.2 s) divided by their time; over the frames
    /// there are early in the pour, 0 before two ([`crate::EstimateFlow`]).
    pub flow_g_s: f64,
}

impl StopQuery {
    /// The plan's own decision: rotate back once the estimate, plus what a stalled delivery
    /// most likely holds, reaches the stop weight ([`Reason::StopWeight`]). The paper's
    /// overpour rule is exactly this; other rules may use it as their fallback.
    pub fn stop_weight_decision(&self) -> Decision {
        self.decision_at(self.plan.stop_weight_g)
    }

    /// Rotate back once the estimate, plus what a stalled delivery most likely holds, reaches
    /// `stop_weight_g` ([`Reason::StopWeight`] with it and the query's flow): the plan's own
    /// ([`StopQuery::stop_weight_decision`]) or one a rule chose for the flow it sees.
    pub fn decision_at(&self, stop_weight_g: f64) -> Decision {
        let estimate_g = self.estimate_g + self.extrapolated_g;
        if estimate_g >= stop_weight_g {
            Decision::RotateBack {
                reason: Reason::StopWeight {
                    estimate_g,
                    stop_weight_g,
                    extrapolated_g: self.extrapolated_g,
                    flow_g_s: self.flow_g_s,
                },
                estimate_g,
            }
        } else {
            Decision::Continue
        }
    }
}

/// A rule's answer.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Go on tilting.
    Continue,
    /// Rotate back now.
    RotateBack {
        /// Why, as the transition records it.
        reason: Reason,
        /// The estimate the rule decided on, g: it becomes the estimate at rotate-back (the
        /// query's estimate, plus the extrapolation if the rule counted it).
        estimate_g: f64,
    },
}

/// What decides when the forward tilt ends; see the module documentation for the call order.
pub trait StopRule: Send {
    /// Touches the rule's weights so that the next tick finds them in cache; returns a value
    /// to keep the work from being optimised away.
    fn warm(&self) -> f32 {
        0.0
    }

    /// The forward tilt begins; `rest` is the last window before it.
    fn begin(&mut self, rest: &Window);

    /// One window, completed while the wrist moves in `phase`, the wrist `tilt_deg` from
    /// upright (the newest arm report plus the motion commanded since, at the tick: frames
    /// that arrive together after a stalled delivery all read the tick's tilt, within
    /// 9 deg/s x the stall of their own).
    fn read(&mut self, window: &Window, phase: Phase, tilt_deg: f32) -> Reading;

    /// Whether to rotate back now (called in Forward, once per tick, after the tick's frames).
    fn decide(&mut self, query: &StopQuery) -> Decision;
}

/// Adds one window's prediction to the running estimate of poured grams.
///
/// Windows start every `stride_samples` and each spans `window_samples`, so every sample is
/// covered by `window_samples / stride_samples` windows; scaling each window's grams by
/// `stride_samples / window_samples` counts each sample's flow once. With non-overlapping
/// windows (`stride == window`) the grams are added whole. The tick and the offline
/// predictions over recorded trials both use this one function.
#[inline]
pub fn accumulate(w_hat: f64, dw_g: f32, stride_samples: usize, window_samples: usize) -> f64 {
    w_hat + f64::from(dw_g) * stride_samples as f64 / window_samples as f64
}
