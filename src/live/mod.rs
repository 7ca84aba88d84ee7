//! Live pours and grasps on a lab's arm (or the virtual rig, through the same devices): the
//! reader threads, the arm link and the control thread put together, the recorder, the
//! deployment file.
//!
//! - [`session`]: one or many pours: devices opened, threads started, each pour recorded;
//! - [`deploy`]: `robocap.toml`, the lab's devices and settings;
//! - [`record`]: a pour's telemetry into a trial of the dataset layout;
//! - [`grasp`]: one gripper closing recorded and classified;
//! - [`home`]: the wrist brought back upright, slowly;
//! - [`refusal`]: why a pour was refused before the wrist moved.

pub mod deploy;
pub mod grasp;
pub mod home;
pub mod record;
pub mod refusal;
pub mod session;
