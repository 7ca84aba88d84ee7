//! The arm: a blocking client of the xArm's command port for set-up, a reader of its report
//! stream, and the two threads that carry [`ArmCommand`](super::ArmCommand)s to the arm and
//! [`ArmEvent`](super::ArmEvent)s back while the control loop runs. See `docs/arm.md`.
//!
//! * [`client`]: [`XarmClient`] — connect, `call`, typed helpers, `prepare_for_velocity`,
//!   the gripper through register 124; [`ArmError`].
//! * [`report`]: [`ReportStream`] — port 30003.
//! * [`thread`]: [`spawn_arm_link`], [`ArmLink`], [`ArmLinkConfig`], the counters.

pub mod client;
pub mod events;
pub mod report;
pub mod thread;

pub use client::{
    register_name, ArmError, ErrWarn, Expect, FirmwareVersion, OwnedReply, Site, StatusBits,
    XarmClient, GRIPPER_MAX_OPENING_MM, GRIPPER_PULSES_PER_MM, MAX_JOINT_SPEED_RAD_S,
    MAX_VELOCITY_DURATION_S, MIN_FIRMWARE,
};
pub use events::{ack_status, acknowledged_command, arm_state, is_velocity_mode};
pub use report::ReportStream;
pub use thread::{
    spawn_arm_link, ArmLink, ArmLinkConfig, ArmLinkCounts, ArmLinkReport, ArmLinkStats,
    STOP_VELOCITY_DURATION_S,
};
