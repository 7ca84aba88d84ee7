//! robocap: capacitive-sensing precision pouring and material classification (RoboCAP).
//!
//! The library holds everything the two binaries share: the dataset layout, the neural-network
//! layers on faer, the Poured Weight Predictor, its trainer, prediction and evaluation, the
//! container and substance classifier, plots.
#![forbid(unsafe_op_in_unsafe_fn)]

pub mod bc;
pub mod classify;
pub mod dataset;
pub mod eval;
pub mod feed;
pub mod io;
pub mod live;
pub mod nn;
pub mod output;
pub mod plot;
pub mod predict;
pub mod proto;
pub mod pwp;
pub mod rig;
pub mod rng;
pub mod sim;
pub mod stop;
pub mod train;
