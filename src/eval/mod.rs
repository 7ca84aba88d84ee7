//! Offline evaluation of trained models on recorded trials (`robocap eval-pwp`).
//!
//! - [`fit`]: least-squares quadratic fits (calibration maps; reusable for overpour fits).
//! - [`pwp`]: the PWP's metrics on one trial (tracking, final-total and level errors) and
//!   their means over trials, as pure functions of prediction rows and the trial.
//! - [`crossval`]: which model judges which trial (never one that trained on it), calibration
//!   on each model's own training trials, and the whole evaluation with its JSON report.
//! - [`figure`]: the per-trial plot (measured weight, shifted estimate, stop levels).
//! - [`table`]: the plain-text summary table.
//! - [`owe_collect`]: uncorrected pours on the virtual rig for an overpour fit.
//! - [`replay`]: the stop decision replayed on recorded pours (`robocap eval-replay`).
//! - [`classify`]: classifiers on their test closings, Table I (`robocap eval-classify`).
//! - [`pour_eval`]: the paper's closed-loop pour experiment in virtual time (`robocap eval-pour`).

pub mod classify;
pub mod clock;
pub mod crossval;
pub mod figure;
pub mod fit;
pub mod owe_collect;
pub mod pour_eval;
pub mod pwp;
pub mod record;
pub mod replay;
pub mod table;

pub use crossval::{choose_model, evaluate_pwp, ModelChoice, PwpEvalConfig, PwpEvaluation};
pub use fit::{eval_quadratic, eval_quadratic_flow, fit_quadratic, fit_quadratic_flow};
