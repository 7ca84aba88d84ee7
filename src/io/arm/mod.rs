//! The arm: a blocking client of the xArm's command port for set-up, a reader of its report
//! stream, and the two threads that carry [`ArmCommand`](robocap_controller::ArmCommand)s to the arm and
//! [`ArmEvent`](robocap_controller::ArmEvent)s back while the control loop runs. See `docs/arm.md`.
//!
//! * [`client`]: [`XarmClient`] — connect, `call`, typed helpers, `prepare_for_velocity`.
//! * [`gripper`]: the gripper through register 124 (more methods of [`XarmClient`]).
//! * [`reply`]: [`OwnedReply`], [`Expect`] — a checked reply and how its status is read.
//! * [`error`]: [`ArmError`] and the names its messages use.
//! * [`firmware`]: [`FirmwareVersion`], [`MIN_FIRMWARE`].
//! * [`report`]: [`ReportStream`] — port 30003.
//! * [`thread`]: [`spawn_arm_link`], [`ArmLink`], [`ArmLinkConfig`], the counters.

pub mod client;
pub mod error;
pub mod events;
pub mod firmware;
pub mod gripper;
pub mod reply;
pub mod report;
pub mod thread;

pub use client::{ErrWarn, XarmClient, MAX_JOINT_SPEED_RAD_S, MAX_VELOCITY_DURATION_S};
pub use error::{register_name, ArmError, Site, StatusBits};
pub use events::{ack_status, acknowledged_command, arm_state, is_velocity_mode};
pub use firmware::{FirmwareVersion, MIN_FIRMWARE};
pub use gripper::{GRIPPER_MAX_OPENING_MM, GRIPPER_PULSES_PER_MM};
pub use reply::{Expect, OwnedReply, MAX_REPLY_LEN};
pub use report::ReportStream;
pub use thread::{
    spawn_arm_link, ArmLink, ArmLinkConfig, ArmLinkCounts, ArmLinkReport, ArmLinkStats,
    STOP_VELOCITY_DURATION_S,
};
