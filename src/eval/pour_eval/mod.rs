//! The paper's closed-loop pour experiment in virtual time (`robocap eval-pour`).
//!
//! RoboCAP's pour evaluation: 5 substances x 4 targets (50, 75, 100, 125 g) x 10 pours, each
//! judged by the weight that ends up on the scale (the paper: 3.2 g mean absolute error, against
//! 23.9 g for behaviour cloning). Here every pour is the real decision code
//! ([`Controller::tick`](robocap_controller::Controller::tick), driven by
//! [`lockstep::run`](crate::feed::lockstep::run)) against the simulator, in virtual time.
//!
//! - [`GridConfig::cases`]: the grid of [`PourCase`]s (substance x target x repeat). Each pour
//!   has its own simulator seed, a function of the grid's seed, the substance, the target and
//!   the repeat ([`pour_seed`]), so a pour's numbers do not depend on which other pours were
//!   asked for, and its own fill, drawn uniformly from the grid's range and raised to at least
//!   the target plus a margin.
//! - [`run_cases`]: the pours on a few threads, a callback as each finishes, the results in
//!   case order. A pour that could not be set up or panicked is a [`PourStatus::Error`] result,
//!   not a lost one.
//! - [`summarize`]: mean and max absolute error per substance x target, per substance, per
//!   target and overall, on the scale's settled weight and on the simulator's truth. Aborted,
//!   unfinished and failed pours are counted in every group (`failed`) and left out of its
//!   error statistics; pours that rotated back at the maximum angle or the time limit instead
//!   of at the stop weight count in the errors and are counted (`limit_stops`).
//! - Files: [`results_csv`] (one row per pour), [`summary_table`] (the paper's table as text),
//!   [`save_fig8`] (final weight against target, one panel per substance) and
//!   [`save_trace_png`] (one pour over time, like Fig. 7, with the truth).
//!
//! The final weight of a pour is
//! [`PourLog::settled_scale_g`](crate::feed::log::PourLog::settled_scale_g): the median scale
//! reading over the last 0.5 s of the run, which ends `settle_s` after the wrist is back upright.
//!
//! The files, one job each:
//! - `grid.rs`: which pours to make ([`GridConfig`] -> [`PourCase`]s), their seeds and fills.
//! - `factory.rs`: each pour's controller ([`ControllerFactory`]: PWP, overpour
//!   calibrations, control settings), checked before pouring.
//! - `run.rs`: the pours through the tick against the simulator ([`run_case`],
//!   [`run_cases`]) and what each yields ([`PourResult`]).
//! - `stats.rs`: error statistics per group ([`ErrorStats`], [`summarize`]) and the paper's
//!   table ([`summary_table`]).
//! - `output.rs`: the files: `results.csv` ([`results_csv`]), Fig. 8 ([`save_fig8`]) and the
//!   trace plots ([`save_traces`]).

mod factory;
mod grid;
mod output;
mod run;
mod stats;

pub use factory::ControllerFactory;
pub use grid::{mark_traces, pour_seed, GridConfig, PourCase, PAPER_SUBSTANCES, PAPER_TARGETS_G};
pub use output::{
    fig8_plots, results_csv, save_fig8, save_trace_png, save_traces, RESULTS_COLUMNS,
};
pub use run::{run_case, run_cases, PourResult, PourStatus, PourTrace, StopReason};
pub use stats::{
    max, mean, summarize, summary_table, CellSummary, ErrorStats, FailureNote, PourEvalSummary,
    SubstanceSummary, TableBasis, TargetSummary,
};
