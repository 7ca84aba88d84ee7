//! What a rig is started with: addresses, symlink folder, the world, and the fault schedule.
//! Every field has a TOML key (`robocap rig --config rig.toml`); the CLI's flags override them.
//!
//! ```toml
//! seed = 7                      # fault schedule (the world has its own seed under [world])
//! bind = "127.0.0.1"
//! command_port = 502            # 0 = any free port
//! report_port = 30003
//! link_dir = "/tmp/robocap-rig" # symlinks teensy0, teensy1, scale
//! scale_boot_s = 0.2            # the scale's Arduino resets when its port is opened
//!
//! [world]
//! substance = "water"
//! container = "pp"
//! fill_g = 150.0
//! initial_wrist_deg = 0.0       # the wrist starts tilted this far off upright
//!
//! [faults.teensy0]              # also teensy1, scale
//! drop_p = 0.001                # per byte
//! corrupt_p = 0.001             # per byte
//! vanish = [{ at_s = 5.0, for_s = 2.0 }]
//!
//! [faults.teensy1]              # (Teensys only) delivery stalls and garbage bursts
//! stall_per_s = 0.2             # random stalls per second ...
//! stall_ms = [50.0, 300.0]      # ... each lasting a uniform draw in this range (the default)
//! stall = [{ at_s = 3.0, for_s = 0.2 }]   # and fixed ones
//! garbage_frame_p = 0.01        # per frame: a burst of 1-16 0xFF-rich random bytes ...
//! garbage_mode = "insert"       # ... inserted into it, or "overwrite" in place
//!
//! [faults.electrodes]           # e0-e4 first jaw, e5-e9 second
//! stuck = [3]
//! saturated = [7]
//! from_s = 0.0
//!
//! [faults.scale]
//! garbage_p = 0.05              # per line
//! overload = [{ at_s = 10.0, for_s = 1.0 }]
//! batch_lines = 3               # lines held and written 3 at a time (one read gets them all)
//! batch_p = 1.0                 # probability that a group is batched (default 1)
//!
//! [faults.arm]
//! reply_delay_ms = 2.0
//! reply_jitter_ms = 1.0
//! stall_p = 0.01
//! stall_ms = 190.0
//! error_code = 31
//! error_after_motion_s = 1.0
//! drop_after_s = 20.0
//! drop_count = 1
//! stop_after_motion_s = 2.5     # a protective stop: the arm halts where it stands, state 4
//! ```

use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::time::Duration;

use super::link::DelaySchedule;

use serde::{Deserialize, Serialize};

pub use super::link::{GarbageMode, Window};

/// Latest time any fault may start or last, s (an hour: far past any pour).
pub const MAX_FAULT_S: f64 = 3600.0;
/// Longest delay or stall of a fault, ms (a minute).
pub const MAX_FAULT_MS: f64 = 60_000.0;
/// Most grams a simulated container may hold.
pub const MAX_FILL_G: f64 = 10_000.0;

/// Everything [`super::Rig::start`] needs. `Default` is a fault-free rig on 127.0.0.1 with
/// free ports and a private symlink folder.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct RigConfig {
    /// Seed of every fault schedule and of the Teensy clocks (boot offsets, jitter).
    pub seed: u64,
    /// Address the arm's TCP ports listen on (loopback only in tests).
    pub bind: IpAddr,
    /// The private protocol's port (the official SDK uses 502). 0 = any free port.
    pub command_port: u16,
    /// The report stream's port (30003 for the SDK's `report_type='real'`). 0 = any free port.
    pub report_port: u16,
    /// Where the stable symlinks `teensy0`, `teensy1`, `scale` go. `None`: a fresh private
    /// folder under the temp dir, removed at stop.
    pub link_dir: Option<PathBuf>,
    /// Seconds the scale's Arduino stays silent after its port is opened (it resets on open;
    /// a real Uno takes about 1.6 s, bootloader and `tare()`), before its banner.
    pub scale_boot_s: f64,
    /// The simulated world.
    pub world: WorldSettings,
    /// The fault schedule.
    pub faults: Faults,
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig {
            seed: 0,
            bind: IpAddr::V4(Ipv4Addr::LOCALHOST),
            command_port: 0,
            report_port: 0,
            link_dir: None,
            scale_boot_s: 0.2,
            world: WorldSettings::default(),
            faults: Faults::default(),
        }
    }
}

/// The world's settings that a rig's config can change; unset fields keep the simulator's
/// defaults (PP cup, water, 150 g).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldSettings {
    /// The container gripped, by its simulator name (unset: the PP cup).
    pub container: Option<String>,
    /// The substance in it, by its simulator name (unset: water).
    pub substance: Option<String>,
    /// Grams in the container at the start (unset: 150).
    pub fill_g: Option<f64>,
    /// Recording day, which sets the boards' offsets and gain (unset: 0).
    pub day: Option<u32>,
    /// Seed of the world's randomness (unset: 0; the rig's own faults draw from its `seed`).
    pub seed: Option<u64>,
    /// The gripper's opening at the start, mm: unset holds the container in a closed grasp
    /// (a pour), a value starts open with the container standing between the jaws (a grasp
    /// for `robocap classify`; 90 is fully open).
    pub initial_opening_mm: Option<f64>,
    /// The wrist's (joint 7's) tilt at the start, degrees off upright (0..=180, towards the
    /// lip): the rig tilts the world there and lets the content settle for 1 s before it
    /// starts (so world time, [`super::Truth::t_s`], runs that much ahead of rig time; a tilt
    /// past the lip angle spills before the start). Unset: upright.
    pub initial_wrist_deg: Option<f64>,
}

/// The fault schedule of every device.
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct Faults {
    /// Serial faults of jaw 0's Teensy.
    pub teensy0: SerialFaults,
    /// Serial faults of jaw 1's Teensy.
    pub teensy1: SerialFaults,
    /// Stuck and saturated electrodes (both jaws).
    pub electrodes: ElectrodeFaults,
    /// Faults of the scale's line and load cell.
    pub scale: ScaleFaults,
    /// Faults of the arm controller: late replies, stalls, errors, dropped connections.
    pub arm: ArmFaults,
}

impl Faults {
    /// The serial faults of Teensy `jaw` (0 or 1).
    pub fn teensy(&self, jaw: usize) -> &SerialFaults {
        if jaw == 0 {
            &self.teensy0
        } else {
            &self.teensy1
        }
    }

    /// Mutable access to the serial faults of Teensy `jaw`.
    pub fn teensy_mut(&mut self, jaw: usize) -> &mut SerialFaults {
        if jaw == 0 {
            &mut self.teensy0
        } else {
            &mut self.teensy1
        }
    }
}

/// Byte-level faults, vanishing, delivery stalls and garbage bursts of one Teensy.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SerialFaults {
    /// Probability that a byte is lost.
    pub drop_p: f64,
    /// Probability that a byte arrives altered.
    pub corrupt_p: f64,
    /// Windows during which the device is unplugged (pty closed, symlink gone).
    pub vanish: Vec<Window>,
    /// Windows during which every byte it sends is random (a wrong baud rate, a noisy cable).
    pub garbage: Vec<Window>,
    /// Random delivery stalls per second of rig time (Teensys only): frames are held back,
    /// then written all at once, each with the `micros()` of when it was sampled.
    pub stall_per_s: f64,
    /// A random stall's length is drawn uniformly in `[min, max]` milliseconds.
    pub stall_ms: [f64; 2],
    /// Fixed delivery stalls: frames sampled inside a window are written at its end.
    pub stall: Vec<Window>,
    /// Probability per frame of a garbage burst (Teensys only): 1-16 random bytes, each 0xFF
    /// with probability 1/2, at a uniform offset inside the frame.
    pub garbage_frame_p: f64,
    /// How a burst goes in: inserted (the stream grows) or written over the frame's bytes.
    pub garbage_mode: GarbageMode,
}

impl Default for SerialFaults {
    fn default() -> Self {
        SerialFaults {
            drop_p: 0.0,
            corrupt_p: 0.0,
            vanish: Vec::new(),
            garbage: Vec::new(),
            stall_per_s: 0.0,
            stall_ms: [50.0, 300.0],
            stall: Vec::new(),
            garbage_frame_p: 0.0,
            garbage_mode: GarbageMode::Insert,
        }
    }
}

/// Electrode faults (indices e0-e9: e0-e4 the first jaw's Teensy, e5-e9 the second's).
#[derive(Debug, Clone, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ElectrodeFaults {
    /// Electrodes that freeze at the count they read at `from_s`.
    pub stuck: Vec<usize>,
    /// Electrodes that read 65535 (touchRead's overflow value) from `from_s` on.
    pub saturated: Vec<usize>,
    /// When the electrode faults start, seconds of rig time.
    pub from_s: f64,
}

/// Faults of the scale's serial line.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScaleFaults {
    /// Probability that a byte is lost.
    pub drop_p: f64,
    /// Probability that a byte arrives altered.
    pub corrupt_p: f64,
    /// Windows during which the scale is unplugged (pty closed, symlink gone).
    pub vanish: Vec<Window>,
    /// Probability that a line is replaced by a line of printable garbage.
    pub garbage_p: f64,
    /// Windows during which the load cell is overloaded and the sketch prints its saturated
    /// reading ([`super::scale::OVERLOAD_G`]).
    pub overload: Vec<Window>,
    /// Lines held and written this many at a time, so a reader completes several lines in one
    /// read (0 or 1: off).
    pub batch_lines: usize,
    /// Probability that a group of lines is batched (otherwise one line goes alone).
    pub batch_p: f64,
}

impl Default for ScaleFaults {
    fn default() -> Self {
        ScaleFaults {
            drop_p: 0.0,
            corrupt_p: 0.0,
            vanish: Vec::new(),
            garbage_p: 0.0,
            overload: Vec::new(),
            batch_lines: 0,
            batch_p: 1.0,
        }
    }
}

/// Faults of the simulated arm controller.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmFaults {
    /// Every command reply held back this long, milliseconds.
    pub reply_delay_ms: f64,
    /// Plus a uniform random extra of up to this, milliseconds.
    pub reply_jitter_ms: f64,
    /// Probability that a reply stalls.
    pub stall_p: f64,
    /// How long a stall holds the reply, milliseconds (xArm users report about 190 ms).
    pub stall_ms: f64,
    /// Stalls happen only from this rig time on, seconds.
    pub stall_from_s: f64,
    /// Controller error raised once joint motion has lasted `error_after_motion_s`
    /// (31: collision caused abnormal current). The arm stops, state 4, until cleaned.
    pub error_code: Option<u8>,
    /// Seconds of joint motion after which `error_code` is raised.
    pub error_after_motion_s: f64,
    /// Connections to the command and report ports are closed this long after they open.
    pub drop_after_s: Option<f64>,
    /// How many connections per port are dropped (then the rig lets clients reconnect).
    pub drop_count: u32,
    /// A protective stop once joint motion has lasted this long, seconds: the arm halts where
    /// it stands and goes to state 4 (stopped) without an error code, still answering and
    /// reporting; `set_state(0)` makes it ready again. Fires once.
    pub stop_after_motion_s: Option<f64>,
}

impl Default for ArmFaults {
    fn default() -> Self {
        ArmFaults {
            reply_delay_ms: 0.0,
            reply_jitter_ms: 0.0,
            stall_p: 0.0,
            stall_ms: 190.0,
            stall_from_s: 0.0,
            error_code: None,
            error_after_motion_s: 0.5,
            drop_after_s: None,
            drop_count: 1,
            stop_after_motion_s: None,
        }
    }
}

impl ArmFaults {
    /// How the simulated arm holds back its command replies. Never panics for faults that
    /// [`RigConfig::validate`] accepts (every duration within [`MAX_FAULT_MS`]).
    pub fn reply_schedule(&self) -> DelaySchedule {
        DelaySchedule {
            fixed: Duration::from_secs_f64(self.reply_delay_ms * 1e-3),
            jitter: Duration::from_secs_f64(self.reply_jitter_ms * 1e-3),
            stall_p: self.stall_p,
            stall: Duration::from_secs_f64(self.stall_ms * 1e-3),
            stall_from_s: self.stall_from_s,
        }
    }
}

impl RigConfig {
    /// Parses a TOML config.
    pub fn from_toml(text: &str) -> Result<RigConfig, ConfigError> {
        let cfg: RigConfig = toml::from_str(text).map_err(ConfigError::Syntax)?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks ranges; the error names the key at fault.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let prob = |key: &str, value: f64| {
            if (0.0..=1.0).contains(&value) {
                Ok(())
            } else {
                Err(ConfigError::Probability {
                    key: key.to_owned(),
                    value,
                })
            }
        };
        let windows = |key: &str, ws: &[Window]| {
            for w in ws {
                let ok = |v: f64| v.is_finite() && v <= MAX_FAULT_S;
                if !(ok(w.at_s) && ok(w.for_s) && w.at_s >= 0.0 && w.for_s > 0.0) {
                    return Err(ConfigError::Window {
                        key: key.to_owned(),
                        at_s: w.at_s,
                        for_s: w.for_s,
                    });
                }
            }
            Ok(())
        };
        let fault_s = format!("[0, {MAX_FAULT_S}]");
        for (name, f) in [
            ("teensy0", &self.faults.teensy0),
            ("teensy1", &self.faults.teensy1),
        ] {
            prob(&format!("faults.{name}.drop_p"), f.drop_p)?;
            prob(&format!("faults.{name}.corrupt_p"), f.corrupt_p)?;
            if f.drop_p + f.corrupt_p > 1.0 {
                return Err(ConfigError::ProbabilitySum {
                    device: format!("faults.{name}"),
                });
            }
            windows(&format!("faults.{name}.vanish"), &f.vanish)?;
            windows(&format!("faults.{name}.garbage"), &f.garbage)?;
            windows(&format!("faults.{name}.stall"), &f.stall)?;
            within(
                &format!("faults.{name}.stall_per_s"),
                f.stall_per_s,
                100.0,
                "[0, 100]",
            )?;
            let [min, max] = f.stall_ms;
            if !(min.is_finite()
                && max.is_finite()
                && min > 0.0
                && min <= max
                && max <= MAX_FAULT_MS)
            {
                return Err(ConfigError::StallRange {
                    key: format!("faults.{name}.stall_ms"),
                    min,
                    max,
                });
            }
            prob(&format!("faults.{name}.garbage_frame_p"), f.garbage_frame_p)?;
        }
        let s = &self.faults.scale;
        prob("faults.scale.drop_p", s.drop_p)?;
        prob("faults.scale.corrupt_p", s.corrupt_p)?;
        if s.drop_p + s.corrupt_p > 1.0 {
            return Err(ConfigError::ProbabilitySum {
                device: "faults.scale".into(),
            });
        }
        prob("faults.scale.garbage_p", s.garbage_p)?;
        windows("faults.scale.vanish", &s.vanish)?;
        windows("faults.scale.overload", &s.overload)?;
        prob("faults.scale.batch_p", s.batch_p)?;
        if s.batch_lines > MAX_BATCH_LINES {
            return Err(ConfigError::BatchLines(s.batch_lines));
        }
        let e = &self.faults.electrodes;
        if let Some(&i) = e.stuck.iter().chain(&e.saturated).find(|&&i| i >= 10) {
            return Err(ConfigError::NoSuchElectrode(i));
        }
        within("faults.electrodes.from_s", e.from_s, MAX_FAULT_S, &fault_s)?;
        let a = &self.faults.arm;
        // Bounded above too: these become `Duration`s in the simulated arm's thread, which
        // panicked on `reply_delay_ms = 1e300`.
        for (key, v, max) in [
            ("reply_delay_ms", a.reply_delay_ms, MAX_FAULT_MS),
            ("reply_jitter_ms", a.reply_jitter_ms, MAX_FAULT_MS),
            ("stall_ms", a.stall_ms, MAX_FAULT_MS),
            ("stall_from_s", a.stall_from_s, MAX_FAULT_S),
            ("error_after_motion_s", a.error_after_motion_s, MAX_FAULT_S),
        ] {
            within(&format!("faults.arm.{key}"), v, max, &format!("[0, {max}]"))?;
        }
        prob("faults.arm.stall_p", a.stall_p)?;
        if a.error_code == Some(0) {
            return Err(ConfigError::ZeroErrorCode);
        }
        if let Some(d) = a.drop_after_s {
            within("faults.arm.drop_after_s", d, MAX_FAULT_S, &fault_s)?;
        }
        if let Some(d) = a.stop_after_motion_s {
            within("faults.arm.stop_after_motion_s", d, MAX_FAULT_S, &fault_s)?;
        }
        if let Some(d) = self.world.initial_wrist_deg {
            within("world.initial_wrist_deg", d, 180.0, "0..=180")?;
        }
        within("scale_boot_s", self.scale_boot_s, 10.0, "0..10")?;
        if let Some(f) = self.world.fill_g {
            within("world.fill_g", f, MAX_FILL_G, &format!("[0, {MAX_FILL_G}]"))?;
        }
        if let Some(o) = self.world.initial_opening_mm {
            within(
                "world.initial_opening_mm",
                o,
                crate::sim::gripper::MAX_OPENING_MM,
                "0..=90 (fully open)",
            )?;
        }
        Ok(())
    }
}

/// Most lines the scale may send in one burst (`faults.scale.batch_lines`).
const MAX_BATCH_LINES: usize = 64;

/// `value` of `key` finite and in `0..=max`, or [`ConfigError::OutOfRange`] showing `range`.
fn within(key: &str, value: f64, max: f64, range: &str) -> Result<(), ConfigError> {
    if value.is_finite() && (0.0..=max).contains(&value) {
        Ok(())
    } else {
        Err(ConfigError::OutOfRange {
            key: key.to_owned(),
            value,
            range: range.to_owned(),
        })
    }
}

/// What is wrong with a rig config; every message names the TOML key at fault.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Not TOML, a key the config does not have, or a value of the wrong type.
    #[error("{0}")]
    Syntax(toml::de::Error),
    /// A probability outside `[0, 1]`.
    #[error("{key} = {value}: a probability must lie in [0, 1]")]
    Probability {
        /// The key, e.g. `faults.scale.drop_p`.
        key: String,
        /// Its value.
        value: f64,
    },
    /// A device's drop and corruption probabilities add up to more than 1.
    #[error("{device}: drop_p + corrupt_p exceeds 1")]
    ProbabilitySum {
        /// The device's table, e.g. `faults.teensy0`.
        device: String,
    },
    /// A fault window that starts before 0, lasts no time, or lies beyond [`MAX_FAULT_S`].
    #[error(
        "{key}: window at_s = {at_s}, for_s = {for_s} needs at_s in [0, {MAX_FAULT_S}] and for_s in (0, {MAX_FAULT_S}]"
    )]
    Window {
        /// The list of windows, e.g. `faults.scale.vanish`.
        key: String,
        /// The window's start.
        at_s: f64,
        /// The window's length.
        for_s: f64,
    },
    /// A number outside its range (or not finite).
    #[error("{key} = {value}: must lie in {range}")]
    OutOfRange {
        /// The key, e.g. `faults.arm.reply_delay_ms`.
        key: String,
        /// Its value.
        value: f64,
        /// The range it must lie in, as written in the message (e.g. `[0, 3600]`).
        range: String,
    },
    /// A Teensy's stall length range that is empty, not positive or beyond [`MAX_FAULT_MS`].
    #[error("{key} = [{min}, {max}]: needs 0 < min <= max <= {MAX_FAULT_MS}")]
    StallRange {
        /// The key, e.g. `faults.teensy1.stall_ms`.
        key: String,
        /// Shortest stall given.
        min: f64,
        /// Longest stall given.
        max: f64,
    },
    /// More scale lines per burst than the rig allows (`MAX_BATCH_LINES`, 64).
    #[error("faults.scale.batch_lines = {0}: at most {MAX_BATCH_LINES}")]
    BatchLines(usize),
    /// A stuck or saturated electrode that the gripper does not have.
    #[error("faults.electrodes: electrode {0} does not exist (e0-e9)")]
    NoSuchElectrode(usize),
    /// An injected arm error code of 0, which means no error.
    #[error("faults.arm.error_code = 0: 0 means no error; leave it out")]
    ZeroErrorCode,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_documented_example_parses() {
        let doc = include_str!("config.rs");
        let example: String = doc
            .lines()
            .skip_while(|l| !l.starts_with("//! ```toml"))
            .skip(1)
            .take_while(|l| !l.starts_with("//! ```"))
            .map(|l| l.trim_start_matches("//!").trim_start_matches(' '))
            .collect::<Vec<_>>()
            .join("\n");
        let cfg = RigConfig::from_toml(&example).unwrap();
        assert_eq!(cfg.command_port, 502);
        assert_eq!(
            cfg.faults.teensy0.vanish,
            vec![Window {
                at_s: 5.0,
                for_s: 2.0
            }]
        );
        assert_eq!(cfg.faults.electrodes.saturated, vec![7]);
        assert_eq!(cfg.faults.arm.error_code, Some(31));
        assert_eq!(cfg.world.substance.as_deref(), Some("water"));
        assert_eq!(cfg.faults.teensy1.stall_ms, [50.0, 300.0]);
        assert_eq!(cfg.faults.teensy1.garbage_mode, GarbageMode::Insert);
        assert_eq!(cfg.faults.scale.batch_lines, 3);
        assert_eq!(cfg.faults.arm.stop_after_motion_s, Some(2.5));
    }

    #[test]
    fn new_fault_keys_parse_and_are_checked() {
        let cfg = RigConfig::from_toml(
            "[faults.teensy0]\nstall_per_s = 1\nstall_ms = [10, 20]\ngarbage_mode = \"overwrite\"\n\
             [world]\ninitial_wrist_deg = 25",
        )
        .unwrap();
        assert_eq!(cfg.faults.teensy0.stall_ms, [10.0, 20.0]);
        assert_eq!(cfg.faults.teensy0.garbage_mode, GarbageMode::Overwrite);
        assert_eq!(cfg.world.initial_wrist_deg, Some(25.0));
        assert_eq!(
            cfg.faults.teensy1.stall_ms,
            [50.0, 300.0],
            "the default range"
        );
        let e = RigConfig::from_toml("[faults.teensy1]\nstall_ms = [300, 50]").unwrap_err();
        assert!(e.to_string().contains("faults.teensy1.stall_ms"), "{e}");
        // Issue 15.3: accepted before, then panicked the simulated arm's thread
        // (`cannot convert float seconds to Duration`) or overflowed a schedule.
        for (text, key) in [
            (
                "[faults.arm]\nreply_delay_ms = 1e300",
                "faults.arm.reply_delay_ms",
            ),
            (
                "[faults.arm]\nreply_jitter_ms = 1e300",
                "faults.arm.reply_jitter_ms",
            ),
            ("[faults.arm]\nstall_ms = 1e300", "faults.arm.stall_ms"),
            (
                "[faults.arm]\nstall_from_s = 1e300",
                "faults.arm.stall_from_s",
            ),
            (
                "[faults.arm]\ndrop_after_s = 1e300",
                "faults.arm.drop_after_s",
            ),
            (
                "[faults.teensy0]\nstall_ms = [1, 1e300]",
                "faults.teensy0.stall_ms",
            ),
            (
                "[faults.teensy0]\nstall_per_s = 1e300",
                "faults.teensy0.stall_per_s",
            ),
            (
                "[[faults.scale.vanish]]\nat_s = 1\nfor_s = 1e300",
                "faults.scale.vanish",
            ),
            (
                "[faults.electrodes]\nfrom_s = 1e300",
                "faults.electrodes.from_s",
            ),
            ("[world]\nfill_g = 1e300", "world.fill_g"),
            (
                "[world]\ninitial_opening_mm = 1e300",
                "world.initial_opening_mm",
            ),
        ] {
            let e = RigConfig::from_toml(text).unwrap_err();
            assert!(e.to_string().contains(key), "{text}: {e}");
        }
        // The largest accepted values are durations the rig's threads can represent.
        let edge = RigConfig::from_toml(
            "[faults.arm]\nreply_delay_ms = 60000\nreply_jitter_ms = 60000\nstall_ms = 60000",
        )
        .unwrap();
        let a = &edge.faults.arm;
        for ms in [a.reply_delay_ms, a.reply_jitter_ms, a.stall_ms] {
            assert!(std::time::Duration::try_from_secs_f64(ms * 1e-3).is_ok());
        }
        let e = RigConfig::from_toml("[faults.teensy0]\ngarbage_mode = \"shuffle\"").unwrap_err();
        assert!(e.to_string().contains("shuffle"), "{e}");
        let e = RigConfig::from_toml("[world]\ninitial_wrist_deg = -5").unwrap_err();
        assert!(e.to_string().contains("world.initial_wrist_deg"), "{e}");
        let e = RigConfig::from_toml("[faults.scale]\nbatch_p = 3").unwrap_err();
        assert!(e.to_string().contains("faults.scale.batch_p"), "{e}");
    }

    #[test]
    fn bad_values_are_named() {
        let e = RigConfig::from_toml("[faults.scale]\ngarbage_p = 2.0").unwrap_err();
        assert!(e.to_string().contains("faults.scale.garbage_p"), "{e}");
        let e = RigConfig::from_toml("[faults.electrodes]\nstuck = [10]").unwrap_err();
        assert!(e.to_string().contains("electrode 10"), "{e}");
        let e = RigConfig::from_toml("[faults.arm]\nstal_p = 0.1").unwrap_err();
        assert!(e.to_string().contains("stal_p"), "{e}");
        assert_eq!(RigConfig::from_toml("").unwrap(), RigConfig::default());
    }
}
