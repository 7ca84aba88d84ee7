//! The simulated xArm 7 controller's state machine: motion enable, mode, state, error and
//! warning codes, joint velocities with their duration, and the xArm gripper behind the tool
//! RS-485 bus. Pure logic — time comes in as an argument; the TCP side
//! (`rig::xarm_server`) turns protocol frames into these calls and back.
//!
//! What it models, and how it follows the real controller (as the official SDK sees it):
//!
//! * **States** (`get_state`): 1 in motion, 2 ready (sleeping), 3 paused, 4 stopped. It powers
//!   up stopped with the motors disabled; `motion_enable(8, 1)` then `set_state(0)` make it
//!   ready. `set_state(4)` (and 6, decelerating stop) stops; `set_state(3)` pauses.
//! * **Modes** (`set_mode`): the new mode takes effect at the next `set_state(0)`, as the SDK's
//!   documentation asks for. Only mode 4 (joint velocity) accepts `vc_set_joint_velocity`.
//! * **Joint velocity** (register 81): the velocities hold until a new command, a stop, or the
//!   command's duration (if > 0 s) expires; then the joints stop. Joint 7 is the world's
//!   wrist (it tilts the container); joints 1-6 integrate their velocities here.
//! * **Reply status byte**: 0x40 while an error code is set, 0x20 while a warning is, 0x10
//!   while the arm is not ready to move (motors off, stopped, or in error); a motion command
//!   the arm is not ready for, or one in the wrong mode, is ignored.
//! * **Errors**: the error fault raises its code once joint motion has lasted long enough; the
//!   arm stops (state 4) until `clean_error`, then needs `motion_enable` and `set_state(0)`.
//! * **Protective stop**: the stop fault halts the joints where they stand once joint motion
//!   has lasted long enough and puts the arm in state 4 without an error code (as a
//!   protective stop or an emergency stop released at once): replies carry 0x10 (not ready),
//!   reports go on, and `set_state(0)` makes it ready again.
//! * **Gripper**: Modbus registers of the xArm gripper (id 8, [`gripper_reg`]): enable
//!   0x0100, mode 0x0101, speed 0x0303, target 0x0700 (32-bit pulses), position 0x0702,
//!   status 0x0000, error 0x000F, reset 0x0109, version 0x0801-0x0803. One pulse is
//!   [`MM_PER_PULSE`] of opening: 850 pulses fully open. The world moves the jaws; a target
//!   reaches it only while the gripper is enabled.

use super::config::ArmFaults;

use crate::proto::xarm::modbus::{gripper_reg, tool_reg, GRIPPER_BAUD_INDEX};

/// Opening of the gripper per position pulse (850 pulses = 85 mm, fully open).
pub const MM_PER_PULSE: f64 = 0.1;

/// The version string `get_version` (register 1) answers: axis 7, type 7, serial numbers,
/// firmware 2.3.0 (>= 1.8.6, so the SDK switches to protocol id 3 after its first report).
pub const VERSION: &str = "7,7,XI1303ROBOCAP,AC1303RIG,v2.3.0";

/// The arm's states as `get_state` reports them.
pub mod state {
    pub use crate::proto::xarm::cmd::state::{
        MOVING, PAUSE as PAUSED, SLEEPING as READY, STOP as STOPPED,
    };
}

/// Reply status bits (byte 7 of a private-protocol reply).
pub mod status {
    use crate::proto::xarm::cmd::Status;
    /// Bit 3: the command was invalid or failed (an unknown register, a bad argument).
    pub const INVALID: u8 = Status::INVALID;
    /// Bit 4: the arm cannot move (not enabled, or stopped by an error until cleaned).
    pub const NOT_READY: u8 = Status::NOT_READY;
    /// Bit 5: a warning is pending.
    pub const WARN: u8 = Status::WARNING;
    /// Bit 6: an error is pending (its code in `get_err_warn_code`).
    pub const ERROR: u8 = Status::ERROR;
}

/// A Modbus exception code for the gripper bus: illegal data address.
pub const MODBUS_ILLEGAL_ADDRESS: u8 = 0x02;

/// The gripper firmware version the rig reports (3.4.3: new enough for the SDK to wait on
/// the status register).
pub const GRIPPER_VERSION: [u16; 3] = [3, 4, 3];

/// What the world's gripper does, for the gripper's read-only registers.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GripperSense {
    /// Opening now, mm.
    pub opening_mm: f64,
    /// Force on the jaws, N (positive when holding something).
    pub force_n: f64,
}

/// The pose the arm starts in (rad): a pouring pose with the wrist (joint 7) at 0.
pub const START_JOINTS: [f64; 7] = [0.0, -0.35, 0.0, 0.75, 0.0, 1.1, 0.0];
/// The TCP pose reported (mm, rad); this rig does no kinematics.
pub const REPORT_POSE: [f32; 6] = [300.0, 0.0, 250.0, std::f32::consts::PI, 0.0, 0.0];

/// The controller (see the module docs).
#[derive(Debug, Clone)]
pub struct ArmModel {
    /// Bit i: joint i+1 enabled.
    enabled_mask: u8,
    state: u8,
    mode: u8,
    pending_mode: Option<u8>,
    error: u8,
    warn: u8,
    /// Joint angles, rad; joint 7 mirrors the world's wrist ([`ArmModel::step`]).
    joints: [f64; 7],
    cmd_vel: [f64; 7],
    vel_until_s: Option<f64>,
    /// Seconds of joint motion so far (drives the error fault).
    motion_s: f64,
    error_fault: Option<(u8, f64)>,
    error_fired: bool,
    /// Seconds of motion after which the arm stops (the protective-stop fault).
    stop_after_s: Option<f64>,
    stop_fired: bool,
    gripper: Gripper,
    /// Count of motion commands accepted (not a queue: velocity commands do not queue).
    accepted_motion: u64,
}

#[derive(Debug, Clone)]
struct Gripper {
    enabled: bool,
    mode: u16,
    speed: u16,
    target_pulse: i32,
    /// A new target for the world, taken by [`ArmModel::take_gripper_target_mm`].
    target_changed: bool,
    error: u16,
}

impl ArmModel {
    /// Powered up: motors off, stopped, mode 0, at [`START_JOINTS`].
    pub fn new(faults: &ArmFaults) -> Self {
        ArmModel {
            enabled_mask: 0,
            state: state::STOPPED,
            mode: 0,
            pending_mode: None,
            error: 0,
            warn: 0,
            joints: START_JOINTS,
            cmd_vel: [0.0; 7],
            vel_until_s: None,
            motion_s: 0.0,
            error_fault: faults
                .error_code
                .map(|code| (code, faults.error_after_motion_s)),
            error_fired: false,
            stop_after_s: faults.stop_after_motion_s,
            stop_fired: false,
            gripper: Gripper {
                enabled: false,
                mode: 0,
                speed: 1500,
                target_pulse: 850,
                target_changed: false,
                error: 0,
            },
            accepted_motion: 0,
        }
    }

    fn all_enabled(&self) -> bool {
        self.enabled_mask & 0x7F == 0x7F
    }

    /// Whether a motion command would be obeyed now.
    pub fn ready(&self) -> bool {
        self.all_enabled() && self.error == 0 && matches!(self.state, state::READY | state::MOVING)
    }

    fn moving(&self) -> bool {
        self.cmd_vel.iter().any(|&v| v != 0.0)
    }

    fn halt(&mut self) {
        self.cmd_vel = [0.0; 7];
        self.vel_until_s = None;
    }

    /// The status byte of a reply sent now.
    pub fn status_byte(&self) -> u8 {
        let mut s = 0;
        if self.error != 0 {
            s |= status::ERROR;
        }
        if self.warn != 0 {
            s |= status::WARN;
        }
        if !self.ready() {
            s |= status::NOT_READY;
        }
        s
    }

    /// `get_state`: 1 while joints move, else the state.
    pub fn state(&self) -> u8 {
        if self.state == state::READY && self.moving() {
            state::MOVING
        } else {
            self.state
        }
    }

    /// The mode in effect.
    pub fn mode(&self) -> u8 {
        self.mode
    }

    /// `(error_code, warn_code)`.
    pub fn err_warn(&self) -> (u8, u8) {
        (self.error, self.warn)
    }

    /// Commands waiting in the controller's queue (velocity commands never queue).
    pub fn cmd_num(&self) -> u16 {
        0
    }

    /// Joint angles, rad.
    pub fn joints(&self) -> [f32; 7] {
        self.joints.map(|j| j as f32)
    }

    /// Commanded joint velocities in effect, rad/s.
    pub fn joint_velocities(&self) -> [f64; 7] {
        self.cmd_vel
    }

    /// Motion commands accepted so far.
    pub fn accepted_motion(&self) -> u64 {
        self.accepted_motion
    }

    /// `motion_enable(axis, on)`: axis 8 = all joints, 1-7 one joint.
    pub fn motion_enable(&mut self, axis: u8, on: bool) -> Result<(), u8> {
        let mask = match axis {
            8 => 0x7F,
            1..=7 => 1 << (axis - 1),
            _ => return Err(status::INVALID),
        };
        if on {
            self.enabled_mask |= mask;
        } else {
            self.enabled_mask &= !mask;
            self.halt();
            self.state = state::STOPPED;
        }
        Ok(())
    }

    /// `set_state(s)`: 0 motion, 3 pause, 4 stop, 6 decelerating stop.
    pub fn set_state(&mut self, s: u8) -> Result<(), u8> {
        match s {
            0 => {
                if self.error != 0 || !self.all_enabled() {
                    return Err(0);
                }
                if let Some(m) = self.pending_mode.take() {
                    self.mode = m;
                }
                self.state = state::READY;
            }
            3 => {
                self.halt();
                if self.state != state::STOPPED {
                    self.state = state::PAUSED;
                }
            }
            4 | 6 => {
                self.halt();
                self.state = state::STOPPED;
            }
            _ => return Err(status::INVALID),
        }
        Ok(())
    }

    /// `set_mode(m)`: takes effect at the next `set_state(0)`.
    pub fn set_mode(&mut self, m: u8) -> Result<(), u8> {
        if m > 7 {
            return Err(status::INVALID);
        }
        if m != self.mode {
            self.halt();
            self.pending_mode = Some(m);
        } else {
            self.pending_mode = None;
        }
        Ok(())
    }

    /// `clean_error`: clears the error code; the arm stays stopped.
    pub fn clean_error(&mut self) {
        self.error = 0;
    }

    /// `clean_warn`.
    pub fn clean_warn(&mut self) {
        self.warn = 0;
    }

    /// `vc_set_joint_velocity(v, sync, duration)` at rig time `t_s`. `duration_s` > 0 stops
    /// the joints after that long; `None`, 0 or negative: until the next command.
    /// `Err(status)`: ignored, and why (in error, not ready, wrong mode).
    pub fn set_joint_velocity(
        &mut self,
        t_s: f64,
        v: [f32; 7],
        duration_s: Option<f32>,
    ) -> Result<(), u8> {
        if self.error != 0 {
            return Err(status::ERROR);
        }
        if !self.ready() {
            return Err(status::NOT_READY);
        }
        if self.mode != 4 {
            return Err(status::INVALID);
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(status::INVALID);
        }
        self.cmd_vel = v.map(f64::from);
        self.vel_until_s = match duration_s {
            Some(d) if d > 0.0 => Some(t_s + d as f64),
            _ => None,
        };
        self.accepted_motion += 1;
        Ok(())
    }

    /// Advances the controller by `dt_s` ending at rig time `t_s`, with the world's wrist at
    /// `wrist_rad`; returns the wrist velocity (rad/s) to command for this step.
    pub fn step(&mut self, t_s: f64, dt_s: f64, wrist_rad: f64) -> f64 {
        if self.vel_until_s.is_some_and(|until| t_s >= until) {
            self.halt();
        }
        if self.moving() {
            self.motion_s += dt_s;
            if let Some((code, after_s)) = self.error_fault {
                if !self.error_fired && self.motion_s >= after_s {
                    self.error_fired = true;
                    self.error = code;
                    self.halt();
                    self.state = state::STOPPED;
                    tracing::info!(t_s, code, "rig fault: arm error raised mid-motion");
                }
            }
            if let Some(after_s) = self.stop_after_s {
                if !self.stop_fired && self.motion_s >= after_s && self.moving() {
                    self.stop_fired = true;
                    self.halt();
                    self.state = state::STOPPED;
                    tracing::info!(t_s, wrist_rad, "rig fault: arm stopped mid-motion");
                }
            }
        }
        for i in 0..6 {
            self.joints[i] += self.cmd_vel[i] * dt_s;
        }
        self.joints[6] = wrist_rad;
        self.cmd_vel[6]
    }

    // -- tool bus and gripper -----------------------------------------------------------------

    /// A 16-bit tool-bus register read (register 128): the bus's baud rate.
    pub fn tgpio_read16(&self, addr: u16) -> Option<i32> {
        match addr {
            tool_reg::MODBUS_BAUDRATE => Some(GRIPPER_BAUD_INDEX),
            _ => None,
        }
    }

    /// A 16-bit tool-bus register write (register 127). Only 2 Mbaud exists on this bus.
    pub fn tgpio_write16(&mut self, addr: u16, value: f32) -> bool {
        match addr {
            tool_reg::MODBUS_BAUDRATE_WRITE => value as i32 == GRIPPER_BAUD_INDEX,
            tool_reg::SOFT_REBOOT => true,
            _ => false,
        }
    }

    /// Writes gripper holding registers starting at `addr`; `Err` is a Modbus exception code.
    pub fn gripper_write(&mut self, addr: u16, values: &[u16]) -> Result<(), u8> {
        match (addr, values) {
            (gripper_reg::CON_EN, [v]) => self.gripper.enabled = *v != 0,
            (gripper_reg::CON_MODE, [v]) => self.gripper.mode = *v,
            (gripper_reg::POS_SPD, [v]) => self.gripper.speed = *v,
            (gripper_reg::RESET_ERR, [_]) => self.gripper.error = 0,
            (gripper_reg::TARGET_POS, [hi, lo]) => {
                let pulse = ((*hi as u32) << 16 | *lo as u32) as i32;
                self.gripper.target_pulse = pulse.clamp(-10, 850);
                if self.gripper.enabled {
                    self.gripper.target_changed = true;
                }
            }
            _ => return Err(MODBUS_ILLEGAL_ADDRESS),
        }
        Ok(())
    }

    /// Reads gripper holding registers, given what the world's gripper does now.
    pub fn gripper_read(&self, addr: u16, count: u16, sense: GripperSense) -> Result<Vec<u16>, u8> {
        let pos = (sense.opening_mm / MM_PER_PULSE).round() as i32 as u32;
        let target = self.gripper.target_pulse as u32;
        let target_mm = self.gripper.target_pulse.max(0) as f64 * MM_PER_PULSE;
        // 0 at the target, 1 moving, 2 stopped on an object (the SDK's `status & 3`).
        let status = if (sense.opening_mm - target_mm).abs() <= 0.5 {
            0
        } else if sense.force_n > 0.0 {
            2
        } else {
            1
        };
        let value = |a: u16| -> Option<u16> {
            Some(match a {
                gripper_reg::STATUS => status,
                gripper_reg::ERR_CODE => self.gripper.error,
                gripper_reg::CON_EN => self.gripper.enabled as u16,
                gripper_reg::CON_MODE => self.gripper.mode,
                gripper_reg::POS_SPD => self.gripper.speed,
                a if a == gripper_reg::TARGET_POS => (target >> 16) as u16,
                a if a == gripper_reg::TARGET_POS + 1 => target as u16,
                a if a == gripper_reg::CURR_POS => (pos >> 16) as u16,
                a if a == gripper_reg::CURR_POS + 1 => pos as u16,
                a if (gripper_reg::SOFT_VER..gripper_reg::SOFT_VER + 3).contains(&a) => {
                    GRIPPER_VERSION[usize::from(a - gripper_reg::SOFT_VER)]
                }
                _ => return None,
            })
        };
        (0..count)
            .map(|i| value(addr.wrapping_add(i)).ok_or(MODBUS_ILLEGAL_ADDRESS))
            .collect()
    }

    /// A new gripper target for the world (mm of opening), once per change.
    pub fn take_gripper_target_mm(&mut self) -> Option<f64> {
        if std::mem::take(&mut self.gripper.target_changed) {
            Some(self.gripper.target_pulse.max(0) as f64 * MM_PER_PULSE)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ready_arm(faults: &ArmFaults) -> ArmModel {
        let mut a = ArmModel::new(faults);
        a.motion_enable(8, true).unwrap();
        a.set_mode(4).unwrap();
        a.set_state(0).unwrap();
        a
    }

    #[test]
    fn needs_enable_mode_and_state_before_moving() {
        let mut a = ArmModel::new(&ArmFaults::default());
        assert_eq!(a.state(), state::STOPPED);
        assert_ne!(a.status_byte() & status::NOT_READY, 0);
        assert_eq!(
            a.set_joint_velocity(0.0, [0.1; 7], None),
            Err(status::NOT_READY)
        );
        assert_eq!(a.set_state(0), Err(0), "motors off");
        a.motion_enable(8, true).unwrap();
        a.set_mode(4).unwrap();
        assert_eq!(a.mode(), 0, "mode waits for set_state(0)");
        a.set_state(0).unwrap();
        assert_eq!((a.mode(), a.state(), a.status_byte()), (4, state::READY, 0));
        a.set_joint_velocity(0.0, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.2], None)
            .unwrap();
        assert_eq!(a.state(), state::MOVING);
        assert_eq!(a.step(0.001, 0.001, 0.0), 0.2f32 as f64);
        a.set_state(4).unwrap();
        assert_eq!(a.step(0.002, 0.001, 0.0), 0.0);
        assert_eq!(a.state(), state::STOPPED);
    }

    #[test]
    fn duration_stops_the_joints() {
        let mut a = ready_arm(&ArmFaults::default());
        let mut v = [0.0; 7];
        v[6] = 0.5;
        v[0] = 1.0;
        a.set_joint_velocity(1.0, v, Some(0.5)).unwrap();
        let mut t = 1.0;
        let mut last = 0.0;
        while t < 2.0 {
            t += 0.001;
            last = a.step(t, 0.001, 0.0);
            if t < 1.499 {
                assert_eq!(last, 0.5);
            }
        }
        assert_eq!(last, 0.0);
        assert!((a.joints()[0] - (START_JOINTS[0] as f32 + 0.5)).abs() < 0.01);
        assert_eq!(a.state(), state::READY);
    }

    #[test]
    fn error_fault_fires_once_mid_motion() {
        let faults = ArmFaults {
            error_code: Some(31),
            error_after_motion_s: 0.2,
            ..ArmFaults::default()
        };
        let mut a = ready_arm(&faults);
        let mut v = [0.0; 7];
        v[6] = 0.3;
        a.set_joint_velocity(0.0, v, None).unwrap();
        let mut t = 0.0;
        for _ in 0..150 {
            t += 0.001;
            a.step(t, 0.001, 0.0);
        }
        assert_eq!(a.err_warn(), (0, 0));
        for _ in 0..100 {
            t += 0.001;
            a.step(t, 0.001, 0.0);
        }
        assert_eq!(a.err_warn(), (31, 0));
        assert_eq!(a.state(), state::STOPPED);
        assert_ne!(a.status_byte() & status::ERROR, 0);
        assert_eq!(a.set_joint_velocity(t, v, None), Err(status::ERROR));
        a.clean_error();
        a.motion_enable(8, true).unwrap();
        a.set_state(0).unwrap();
        a.set_joint_velocity(t, v, None).unwrap();
        for _ in 0..500 {
            t += 0.001;
            a.step(t, 0.001, 0.0);
        }
        assert_eq!(a.err_warn(), (0, 0), "fires once");
    }

    #[test]
    fn stop_fault_halts_mid_motion_without_an_error() {
        let faults = ArmFaults {
            stop_after_motion_s: Some(0.2),
            ..ArmFaults::default()
        };
        let mut a = ready_arm(&faults);
        let mut v = [0.0; 7];
        v[6] = 0.3;
        a.set_joint_velocity(0.0, v, None).unwrap();
        let mut t = 0.0;
        let mut wrist = 0.0;
        for _ in 0..150 {
            t += 0.001;
            wrist += a.step(t, 0.001, wrist) * 0.001;
        }
        assert_eq!(a.state(), state::MOVING);
        for _ in 0..100 {
            t += 0.001;
            wrist += a.step(t, 0.001, wrist) * 0.001;
        }
        assert_eq!(a.state(), state::STOPPED);
        assert_eq!(a.err_warn(), (0, 0), "a stop, not an error");
        assert!((wrist - 0.06).abs() < 0.002, "stopped at {wrist} rad");
        assert_ne!(a.status_byte() & status::NOT_READY, 0);
        assert_eq!(a.status_byte() & status::ERROR, 0);
        assert_eq!(a.set_joint_velocity(t, v, None), Err(status::NOT_READY));
        a.set_state(0).unwrap();
        a.set_joint_velocity(t, v, None).unwrap();
        for _ in 0..500 {
            t += 0.001;
            a.step(t, 0.001, wrist);
        }
        assert_eq!(a.state(), state::MOVING, "fires once");
    }

    #[test]
    fn gripper_target_reaches_the_world_once_enabled() {
        let mut a = ArmModel::new(&ArmFaults::default());
        a.gripper_write(gripper_reg::TARGET_POS, &[0, 300]).unwrap();
        assert_eq!(
            a.take_gripper_target_mm(),
            None,
            "disabled gripper ignores targets"
        );
        a.gripper_write(gripper_reg::CON_EN, &[1]).unwrap();
        a.gripper_write(gripper_reg::TARGET_POS, &[0, 300]).unwrap();
        assert_eq!(a.take_gripper_target_mm(), Some(30.0));
        assert_eq!(a.take_gripper_target_mm(), None);
        assert_eq!(
            a.gripper_read(
                gripper_reg::CURR_POS,
                2,
                GripperSense {
                    opening_mm: 42.0,
                    force_n: 0.0
                }
            )
            .unwrap(),
            vec![0, 420]
        );
        assert_eq!(a.gripper_write(0x1234, &[1]), Err(MODBUS_ILLEGAL_ADDRESS));
        assert_eq!(a.tgpio_read16(tool_reg::MODBUS_BAUDRATE), Some(11));
    }
}
