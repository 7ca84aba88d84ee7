//! `robocap home`: rotate the wrist back upright, slowly, so that a pour may start.

use crate::pour::load_rig_config;
use anyhow::{Context, Result};
use clap::Args;
use robocap::io::arm::XarmClient;
use robocap::live::deploy::load_setup;
use robocap::live::home::{home_wrist, HomeSettings};
use robocap::rig::Rig;
use robocap_controller::ControlConfig;
use std::path::PathBuf;

pub const ABOUT: &str = "Rotate the wrist back upright (after a fault left it tilted)";

pub const LONG_ABOUT: &str = "\
Rotate the wrist (joint 7) back to upright, slowly, through the same joint-velocity commands a
pour uses (each in force for 0.2 s, so the arm stops if robocap does).

A pour starts only with the wrist within `start_tolerance_deg` (default 2 deg) of
`upright_deg` (default 0 deg, joint 7 as the arm reports it) from robocap.toml's [control]
table, because every tilt is measured from upright; it refuses otherwise and names this
command. An arm fault that stopped the arm where it stood (an error, a stall, a refused
command) leaves the wrist tilted on purpose: clear the cause, then home. An arm in an error
state must be cleared first (the xArm's own tools, or `clean_error` in the SDK).

With --config robocap.toml it moves the lab's arm; without, it starts the virtual rig (a rig
TOML's `[world] initial_wrist_deg` sets where its wrist starts) and homes that, to try it.

Exit code 0 when the wrist is upright, 1 otherwise.

Examples:
  robocap home --config robocap.toml
  robocap home --rig-config rig-tilted.toml";

#[derive(Debug, Args)]
pub struct HomeArgs {
    /// The lab's setup (the arm's address, `[control] upright_deg` and `start_tolerance_deg`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Without --config: the virtual rig's TOML (e.g. `[world] initial_wrist_deg = 10`).
    #[arg(long, conflicts_with = "config")]
    pub rig_config: Option<PathBuf>,
    /// Largest wrist speed, deg/s.
    #[arg(long, default_value_t = 5.0)]
    pub speed: f64,
}

pub fn run(a: HomeArgs) -> Result<()> {
    anyhow::ensure!(
        a.speed.is_finite() && a.speed > 0.0 && a.speed <= 30.0,
        "--speed must be in (0, 30] deg/s, got {}",
        a.speed
    );
    let (addr, io_timeout, control, rig) = match &a.config {
        Some(path) => {
            let setup = load_setup(path)?;
            let arm = setup.devices.arm;
            (arm.command_addr, arm.io_timeout, setup.control, None)
        }
        None => {
            let rig = Rig::start(load_rig_config(a.rig_config.as_deref())?)
                .context("starting the virtual rig")?;
            let arm = robocap::io::arm::ArmLinkConfig::new(rig.command_addr(), rig.report_addr());
            (
                arm.command_addr,
                arm.io_timeout,
                ControlConfig::default(),
                Some(rig),
            )
        }
    };
    let mut client = XarmClient::connect(addr, io_timeout)
        .with_context(|| format!("connecting to the arm at {addr}"))?;
    let mut settings = HomeSettings::for_pour(control.upright_deg, control.start_tolerance_deg);
    settings.speed_deg_s = a.speed;
    let mut last_print = std::time::Instant::now();
    let report = home_wrist(&mut client, &settings, |tilt| {
        if last_print.elapsed().as_secs_f64() >= 0.5 {
            eprintln!("  wrist {tilt:+.1} deg from upright");
            last_print = std::time::Instant::now();
        }
    })?;
    println!(
        "wrist upright: {:+.2} deg -> {:+.2} deg from upright ({:.1} deg) in {:.1} s",
        report.from_deg, report.to_deg, settings.upright_deg, report.seconds
    );
    if let Some(rig) = rig {
        rig.stop().context("stopping the virtual rig")?;
    }
    Ok(())
}
