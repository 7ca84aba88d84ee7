//! An arm that does exactly what it is told, for the tests' scripted feeds: its wrist
//! integrates the commanded velocity over each 10 ms tick, it reports every tick (moving while
//! commanded to, ready otherwise, always in joint-velocity mode) and acknowledges each wrist
//! command on the next tick, 50 us after it was issued. Included by path from the main crate's
//! tests and the controller crate's own, so that one definition serves both. Allocates nothing.

use robocap_controller::{ArmCommand, ArmEvent, ArmState};

/// The arm's state between ticks.
#[derive(Debug, Clone, Copy, Default)]
pub struct IdealArm {
    /// Joint 7 (the wrist), rad.
    pub joint7: f32,
    /// The wrist velocity in force, rad/s.
    pub velocity: f32,
    /// The wrist command of the last tick, acknowledged on this one.
    unacked: Option<u64>,
}

impl IdealArm {
    /// The tick at `now_ns`: the wrist moves 10 ms at the velocity in force, then the arm
    /// reports, and acknowledges last tick's wrist command if there was one.
    pub fn tick(&mut self, now_ns: u64) -> (ArmEvent, Option<ArmEvent>) {
        self.joint7 += self.velocity * 0.01;
        let state = if self.velocity != 0.0 {
            ArmState::Moving
        } else {
            ArmState::Ready
        };
        let report = ArmEvent::velocity_report(now_ns, state, self.joint7);
        let ack = self
            .unacked
            .take()
            .map(|issued| ArmEvent::wrist_accepted(issued, issued + 50_000));
        (report, ack)
    }

    /// Takes the tick's command: a wrist velocity is in force from now (and acknowledged on
    /// the next tick), a stop stops the wrist.
    pub fn obey(&mut self, command: Option<ArmCommand>) {
        match command {
            Some(ArmCommand::Wrist {
                velocity_rad_s,
                issued_ns,
                ..
            }) => {
                self.velocity = velocity_rad_s;
                self.unacked = Some(issued_ns);
            }
            Some(ArmCommand::Stop { .. }) => self.velocity = 0.0,
            _ => {}
        }
    }
}
