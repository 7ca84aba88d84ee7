//! `robocap.toml`: where a lab's devices are and how the loop runs on its PC.
//!
//! ```toml
//! [rig]
//! name = "bench 2, xArm 7 #1234"     # optional: recorded with every pour and calibration
//!
//! [devices]
//! teensy0 = "/dev/robocap-teensy0"   # jaw 0, e0-e4 (udev names, docs/deployment.md)
//! teensy1 = "/dev/robocap-teensy1"   # jaw 1, e5-e9
//! teensy_format = "binary"           # or "text"
//! scale = "/dev/robocap-scale"       # optional: ground truth for the record
//! scale_baud = 57600                 # optional: the HX711 sketch's; a balance's setting
//! arm = "192.168.1.185"              # ports 502 and 30003; or "host:port"
//! arm_report_port = 30003            # optional
//! arm_io_timeout_ms = 200            # optional
//!
//! [realtime]
//! core = 3                           # the isolated core
//! priority = 80                      # SCHED_FIFO 1-99
//! lock_memory = true                 # mlockall
//! spin_us = 0                        # busy-wait before each deadline
//!
//! [model]
//! pwp = "models/pwp.safetensors"
//! calibration = "calibration/pp-cup-modelled"  # owe-<substance>.toml
//! container = "pp"
//!
//! [output]
//! dir = "runs"
//!
//! [classify]                         # robocap classify, robocap pour --substance auto
//! model = "models/classifier.safetensors"
//! min_probability = 0.9              # refuse to pour below this
//!
//! [control]                          # any field of ControlConfig
//! forward_deg_s = 9.0
//! ```
//!
//! Relative paths are taken from the file's folder. Unknown keys are errors that name the key,
//! so a typo never silently falls back to a default.

use super::session::{ClassifySettings, Devices, PourSetup};
use crate::feed::realtime::LoopConfig;
use crate::io::arm::ArmLinkConfig;
use crate::io::teensy_reader::TeensyFormat;
use anyhow::{anyhow, bail, Context, Result};
use robocap_controller::ControlConfig;
use robocap_rt::RtRequest;
use serde::Deserialize;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// Longest `devices.arm_io_timeout_ms` accepted (a minute).
pub const MAX_ARM_IO_TIMEOUT_MS: u64 = 60_000;
/// Fastest `devices.scale_baud` accepted.
pub const MAX_BAUD: u32 = 4_000_000;

/// The xArm's command port.
pub const ARM_COMMAND_PORT: u16 = 502;
/// The xArm's real-time report port.
pub const ARM_REPORT_PORT: u16 = 30003;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    rig: RigSection,
    devices: DevicesSection,
    #[serde(default)]
    realtime: RealtimeSection,
    #[serde(default)]
    model: ModelSection,
    #[serde(default)]
    output: OutputSection,
    #[serde(default)]
    control: ControlConfig,
    #[serde(default)]
    classify: ClassifySettings,
}

/// `[rig]`: which rig this is, in the lab's words.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
struct RigSection {
    name: Option<String>,
}

/// Longest `rig.name` accepted, characters.
pub const MAX_RIG_NAME: usize = 200;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct DevicesSection {
    teensy0: PathBuf,
    teensy1: PathBuf,
    #[serde(default)]
    teensy_format: TeensyFormat,
    scale: Option<PathBuf>,
    scale_baud: Option<u32>,
    arm: String,
    arm_report_port: Option<u16>,
    arm_io_timeout_ms: Option<u64>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct RealtimeSection {
    core: Option<usize>,
    priority: Option<i32>,
    lock_memory: bool,
    spin_us: u64,
}

impl Default for RealtimeSection {
    fn default() -> Self {
        RealtimeSection {
            core: None,
            priority: Some(80),
            lock_memory: true,
            spin_us: 0,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct ModelSection {
    pwp: PathBuf,
    calibration: PathBuf,
    container: String,
}

impl Default for ModelSection {
    fn default() -> Self {
        ModelSection {
            pwp: "models/pwp.safetensors".into(),
            calibration: "calibration/pp-cup-modelled".into(),
            container: "pp".into(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
struct OutputSection {
    dir: PathBuf,
}

impl Default for OutputSection {
    fn default() -> Self {
        OutputSection { dir: "runs".into() }
    }
}

/// `host` (default ports) or `host:port` (command port) to the two addresses.
fn arm_addresses(arm: &str, report_port: Option<u16>) -> Result<(SocketAddr, SocketAddr)> {
    arm_addresses_with(arm, report_port, |with_port| {
        with_port
            .to_socket_addrs()
            .with_context(|| format!("devices.arm: cannot resolve `{arm}`"))?
            .next()
            .ok_or_else(|| anyhow!("devices.arm: `{arm}` resolves to no address"))
    })
}

/// [`arm_addresses`] with `resolve` turning `host:port` into the command address.
fn arm_addresses_with(
    arm: &str,
    report_port: Option<u16>,
    resolve: impl FnOnce(&str) -> Result<SocketAddr>,
) -> Result<(SocketAddr, SocketAddr)> {
    let with_port = if !arm.starts_with('[') && arm.matches(':').count() > 1 {
        format!("[{arm}]:{ARM_COMMAND_PORT}") // a bare IPv6 address
    } else if arm
        .rsplit_once(':')
        .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
    {
        arm.to_owned()
    } else {
        format!("{arm}:{ARM_COMMAND_PORT}")
    };
    let command = resolve(&with_port)?;
    let report = SocketAddr::new(command.ip(), report_port.unwrap_or(ARM_REPORT_PORT));
    Ok((command, report))
}

/// Reads `robocap.toml` into a pour setup; errors name the file and the key.
pub fn load_setup(path: &Path) -> Result<PourSetup> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    parse_setup(path, &text, arm_addresses)
}

/// [`load_setup`] on the file's text, without the network: `devices.arm` must be an IP
/// address (with or without a port), never a host name to resolve, so that checking a file
/// (the fuzz target, tests) does no DNS lookup. `path` names the file in errors and is where
/// relative paths are taken from.
pub fn parse_setup_offline(path: &Path, text: &str) -> Result<PourSetup> {
    parse_setup(path, text, |arm, report_port| {
        arm_addresses_with(arm, report_port, |with_port| {
            with_port
                .parse::<SocketAddr>()
                .with_context(|| format!("devices.arm: `{arm}` is not an IP address"))
        })
    })
}

/// The checks of [`load_setup`]; `resolve` turns `devices.arm` and `devices.arm_report_port`
/// into the command and report addresses.
fn parse_setup(
    path: &Path,
    text: &str,
    resolve: impl FnOnce(&str, Option<u16>) -> Result<(SocketAddr, SocketAddr)>,
) -> Result<PourSetup> {
    let file: File = toml::from_str(text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
    file.control
        .validate()
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    if let Some(baud) = file.devices.scale_baud {
        if !(1..=MAX_BAUD).contains(&baud) {
            bail!(
                "{}: devices.scale_baud {baud} must be 1..={MAX_BAUD}",
                path.display()
            );
        }
    }
    if let Some(name) = &file.rig.name {
        if name.trim().is_empty() || name.chars().count() > MAX_RIG_NAME || name.contains('\n') {
            bail!(
                "{}: rig.name must be one line of 1-{MAX_RIG_NAME} characters",
                path.display()
            );
        }
    }
    let p = file.classify.min_probability;
    if !(0.0..=1.0).contains(&p) {
        bail!(
            "{}: classify.min_probability {p} must lie in 0..1",
            path.display()
        );
    }
    let base = path.parent().unwrap_or(Path::new("."));
    let rel = |p: &Path| {
        if p.is_absolute() {
            p.to_owned()
        } else {
            base.join(p)
        }
    };
    let d = &file.devices;
    let (command, report) =
        resolve(&d.arm, d.arm_report_port).with_context(|| format!("in {}", path.display()))?;
    let mut arm = ArmLinkConfig::new(command, report);
    if let Some(ms) = d.arm_io_timeout_ms {
        if !(1..=MAX_ARM_IO_TIMEOUT_MS).contains(&ms) {
            bail!(
                "{}: devices.arm_io_timeout_ms {ms} must be 1..={MAX_ARM_IO_TIMEOUT_MS}",
                path.display()
            );
        }
        arm.io_timeout = Duration::from_millis(ms);
    }
    let rt = RtRequest {
        core: file.realtime.core,
        priority: file.realtime.priority,
        lock_memory: file.realtime.lock_memory,
    };
    rt.validate()
        .map_err(|e| anyhow!("{}: [realtime]: {e}", path.display()))?;
    // Compared in microseconds: `spin_us * 1000` overflows for absurd values.
    if file.realtime.spin_us >= robocap_controller::TICK_NS / 1_000 {
        bail!(
            "{}: realtime.spin_us {} must be shorter than the 10 ms period",
            path.display(),
            file.realtime.spin_us
        );
    }
    Ok(PourSetup {
        devices: Devices {
            teensy: [rel(&d.teensy0), rel(&d.teensy1)],
            teensy_format: d.teensy_format,
            scale: d.scale.as_deref().map(rel),
            scale_baud: d.scale_baud.unwrap_or(crate::proto::scale::HX711_BAUD),
            arm,
        },
        realtime: LoopConfig {
            spin_ns: file.realtime.spin_us * 1_000,
            rt,
            ..LoopConfig::default()
        },
        model: rel(&file.model.pwp),
        calibration_dir: rel(&file.model.calibration),
        container: file.model.container,
        control: file.control,
        out_dir: rel(&file.output.dir),
        classify: ClassifySettings {
            model: rel(&file.classify.model),
            ..file.classify
        },
        rig: file.rig.name,
        calibration_check: Default::default(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lab_file_becomes_a_setup_with_paths_from_its_folder() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("robocap.toml");
        std::fs::write(
            &path,
            "[devices]\nteensy0 = \"/dev/robocap-teensy0\"\nteensy1 = \"t1\"\n\
             arm = \"127.0.0.1\"\n[realtime]\ncore = 0\n[control]\nforward_deg_s = 6.0\n",
        )
        .unwrap();
        let s = load_setup(&path).unwrap();
        assert_eq!(s.devices.teensy[0], PathBuf::from("/dev/robocap-teensy0"));
        assert_eq!(s.devices.teensy[1], dir.path().join("t1"));
        assert_eq!(s.devices.arm.command_addr.port(), 502);
        assert_eq!(s.devices.arm.report_addr.port(), 30003);
        assert_eq!(s.realtime.rt.core, Some(0));
        assert_eq!(s.realtime.rt.priority, Some(80));
        assert_eq!(s.control.forward_deg_s, 6.0);
        assert_eq!(s.model, dir.path().join("models/pwp.safetensors"));
        assert_eq!(
            arm_addresses("127.0.0.1:5020", Some(30030))
                .unwrap()
                .0
                .port(),
            5020
        );
    }

    #[test]
    fn typos_and_bad_values_name_the_file_and_key() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("robocap.toml");
        let base = "[devices]\nteensy0 = \"a\"\nteensy1 = \"b\"\narm = \"127.0.0.1\"\n";
        for (extra, expect) in [
            ("[realtime]\npriorty = 80\n", "priorty"),
            ("[realtime]\npriority = 120\n", "priority"),
            ("[control]\nback_deg_s = -3\n", "back_deg_s"),
            ("[realtime]\nspin_us = 20000\n", "spin_us"),
            // Issue 15.3: accepted before, and overflowed or broke later.
            ("[realtime]\nspin_us = 18446744073709552\n", "spin_us"),
            (
                "[control]\ncommand_duration_s = 1e300\n",
                "command_duration_s",
            ),
            (
                "[control]\ncommand_duration_s = 1.5\n",
                "command_duration_s",
            ),
            (
                "[control]\npour_time_limit_s = 1e300\n",
                "pour_time_limit_s",
            ),
            ("[control]\njaw_timeout_s = 1e300\n", "jaw_timeout_s"),
            ("[control]\nsettle_s = 1e300\n", "settle_s"),
            ("[control]\nforward_deg_s = 1e300\n", "forward_deg_s"),
            (
                "arm_io_timeout_ms = 18446744073709551615\n",
                "arm_io_timeout_ms",
            ),
            ("scale_baud = 0\n", "scale_baud"),
        ] {
            std::fs::write(&path, format!("{base}{extra}")).unwrap();
            let e = format!("{:#}", load_setup(&path).unwrap_err());
            assert!(e.contains("robocap.toml") && e.contains(expect), "{e}");
        }
    }
}
