//! A pour session against the virtual rig: its devices as a lab's robocap.toml would name
//! them, and the PWP and calibration made for its simulated physics. The live session itself
//! ([`crate::live::session`]) knows nothing of the rig: this is the one place that joins them.

use super::RigHandle;
use crate::feed::realtime::LoopConfig;
use crate::io::arm::ArmLinkConfig;
use crate::io::teensy_reader::TeensyFormat;
use crate::live::session::{ClassifySettings, Devices, PourSetup, CLASSIFIER_MODEL};
use robocap_controller::ControlConfig;
use std::path::{Path, PathBuf};

/// The virtual rig's PWP, relative to the project: trained on simulated pours, as a lab trains
/// its own on its rig's recordings (`models/pwp.safetensors` is the authors' rig's).
pub const VIRTUAL_RIG_MODEL: &str = "models/sim/pwp.safetensors";
/// The virtual rig's overpour calibration, fitted for [`VIRTUAL_RIG_MODEL`].
pub const VIRTUAL_RIG_CALIBRATION: &str = "calibration/sim";

/// A setup against a running virtual rig: its pty Teensys and scale, its TCP arm, its PWP
/// ([`VIRTUAL_RIG_MODEL`]) and overpour calibration ([`VIRTUAL_RIG_CALIBRATION`]).
pub fn virtual_rig_setup(rig: &RigHandle, project_dir: &Path, out_dir: PathBuf) -> PourSetup {
    PourSetup {
        devices: Devices {
            teensy: [rig.teensy_path(0).to_owned(), rig.teensy_path(1).to_owned()],
            teensy_format: TeensyFormat::Binary,
            scale: Some(rig.scale_path().to_owned()),
            scale_baud: crate::proto::scale::HX711_BAUD,
            arm: ArmLinkConfig::new(rig.command_addr(), rig.report_addr()),
        },
        realtime: LoopConfig::default(),
        model: project_dir.join(VIRTUAL_RIG_MODEL),
        calibration_dir: project_dir.join(VIRTUAL_RIG_CALIBRATION),
        container: "pp".into(),
        control: ControlConfig::default(),
        out_dir,
        classify: ClassifySettings {
            model: project_dir.join(CLASSIFIER_MODEL),
            ..ClassifySettings::default()
        },
        rig: Some(crate::stop::provenance::VIRTUAL_RIG_NAME.into()),
        calibration_check: Default::default(),
    }
}
