//! The simulator: capacitive sensing on the gripper, the content of a tilting container, the
//! stream and the scale, stepped in virtual time and seeded.
//!
//! One module per job:
//!
//! - [`materials`]: the table of containers and substances (permittivity, conductivity,
//!   density, viscosity, angles of repose, ...), with sources;
//! - [`geometry`]: volumes and wetted areas of a frustum cut by a plane, and the table that
//!   inverts them;
//! - [`electrodes`]: the jaws' layout, the capacitance model and the Teensy's counts;
//! - [`gripper`]: jaw travel, contact and compliance;
//! - [`flow`]: free surface, weir and granular outflow, films, flight to the cup;
//! - [`scale`]: load cell and HX711;
//! - [`preprocess`]: the authors' filtering of the scale, for like-for-like comparisons;
//! - [`world`]: the stepped world (the API of the virtual rig and the evaluators);
//! - [`pour`], [`grasp`]: full recordings as dataset trials;
//! - [`dataset`]: whole simulated datasets;
//! - [`compare`]: simulated against real pours.
//!
//! How it was calibrated, and where it differs from the real pours: `docs/sim.md`.

pub mod compare;
pub mod dataset;
pub mod electrodes;
pub mod flow;
pub mod geometry;
pub mod grasp;
pub mod gripper;
pub mod materials;
pub mod pour;
pub mod preprocess;
pub mod scale;
pub mod world;

pub use grasp::{simulate_grasp, GraspSimConfig};
pub use materials::{Container, Substance};
pub use pour::{record_pour, simulate_pour, PourRecording, PourSimConfig, WeightOutput};
pub use scale::ScaleConfig;
pub use world::{World, WorldConfig, WorldConfigError};
