//! Bringing the wrist back upright before a pour: `robocap home`.
//!
//! A pour starts only with the wrist within `start_tolerance_deg` of `upright_deg`
//! ([`Fault::NotUpright`](robocap_controller::Fault::NotUpright)), because every tilt, the largest angle and "back at the
//! start" are measured from upright. After an arm fault stopped the wrist where it stood, or
//! after someone moved it by hand, this rotates it back slowly through the same velocity
//! commands a pour uses, each in force for a short duration, so that if robocap stops the arm
//! stops too. It is not on the real-time path: the calling thread reads joint 7 and commands
//! it, 20 times a second.

use crate::io::arm::{ArmError, XarmClient};
use std::time::{Duration, Instant};

/// How `home` moves.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomeSettings {
    /// Joint 7 at upright, deg (`[control] upright_deg`).
    pub upright_deg: f64,
    /// Done within this angle of upright, deg (an eighth of the pour's start tolerance, so
    /// that the pour that follows is well inside it).
    pub done_within_deg: f64,
    /// Largest wrist speed, deg/s (slow: the container may still hold most of its fill).
    pub speed_deg_s: f64,
    /// Give up after this long, s.
    pub timeout_s: f64,
}

impl HomeSettings {
    /// Settings for a pour's `upright_deg` and `start_tolerance_deg`: 5 deg/s, 60 s at most.
    pub fn for_pour(upright_deg: f64, start_tolerance_deg: f64) -> HomeSettings {
        HomeSettings {
            upright_deg,
            done_within_deg: (start_tolerance_deg / 8.0).max(0.05),
            speed_deg_s: 5.0,
            timeout_s: 60.0,
        }
    }
}

/// Where the wrist started and ended, deg from upright.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomeReport {
    /// Before moving.
    pub from_deg: f64,
    /// After the last command.
    pub to_deg: f64,
    /// Seconds it took.
    pub seconds: f64,
}

/// Why the wrist could not be brought upright.
#[derive(Debug, thiserror::Error)]
pub enum HomeError {
    /// The arm would not be prepared or a command failed.
    #[error(transparent)]
    Arm(#[from] ArmError),
    /// The wrist did not get there in time (blocked, or not moving on commands).
    #[error(
        "the wrist is still {tilt_deg:.1} deg from upright after {seconds:.0} s; check that it \
         can move (no error, not blocked) and try again"
    )]
    TimedOut {
        /// The wrist's last tilt from upright, deg.
        tilt_deg: f64,
        /// How long it was commanded before giving up, s.
        seconds: f64,
    },
}

/// Command period and each command's duration: a stalled loop stops the arm within 0.2 s.
const STEP: Duration = Duration::from_millis(50);
const COMMAND_DURATION_S: f32 = 0.2;
/// Speed falls with the remaining angle (1/s) so that it slows into upright without overshoot.
const GAIN_PER_S: f64 = 2.0;
/// Slowest useful speed, deg/s.
const MIN_SPEED_DEG_S: f64 = 0.3;

/// Rotates the wrist to upright; `progress` hears the tilt after every step.
pub fn home_wrist(
    client: &mut XarmClient,
    settings: &HomeSettings,
    mut progress: impl FnMut(f64),
) -> Result<HomeReport, HomeError> {
    client.prepare_for_velocity()?;
    let started = Instant::now();
    let tilt = |c: &mut XarmClient| -> Result<f64, ArmError> {
        Ok(f64::from(c.get_joint_pos()?[6]).to_degrees() - settings.upright_deg)
    };
    let from_deg = tilt(client)?;
    let mut now_deg = from_deg;
    while now_deg.abs() > settings.done_within_deg {
        let seconds = started.elapsed().as_secs_f64();
        if seconds > settings.timeout_s {
            client.set_joint7_velocity(0.0, COMMAND_DURATION_S)?;
            return Err(HomeError::TimedOut {
                tilt_deg: now_deg,
                seconds,
            });
        }
        let speed = (now_deg.abs() * GAIN_PER_S).clamp(MIN_SPEED_DEG_S, settings.speed_deg_s);
        let velocity_deg_s = -now_deg.signum() * speed;
        client.set_joint7_velocity(velocity_deg_s.to_radians() as f32, COMMAND_DURATION_S)?;
        std::thread::sleep(STEP);
        now_deg = tilt(client)?;
        progress(now_deg);
    }
    client.set_joint7_velocity(0.0, COMMAND_DURATION_S)?;
    Ok(HomeReport {
        from_deg,
        to_deg: tilt(client)?,
        seconds: started.elapsed().as_secs_f64(),
    })
}
