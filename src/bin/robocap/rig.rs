//! `robocap rig`: the virtual rig (two Teensys and a scale on ptys, a simulated xArm 7 on TCP)
//! around one simulated world in real time, until Ctrl-C or SIGTERM.

use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::rig::{Device, Rig, RigConfig, RigHandle, Window};
use std::net::IpAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

pub const ABOUT: &str =
    "Run the virtual rig: Teensys and scale on pseudo-terminals, a simulated xArm 7 on TCP";

pub const LONG_ABOUT: &str = "\
Run the virtual rig around one simulated world in real time, until Ctrl-C or SIGTERM:

  teensy0, teensy1  pseudo-terminals streaming the authors' 17-byte frames (FF FF FF, five
                    little-endian u16 counts, little-endian u32 micros()) at 100 Hz
  scale             a pseudo-terminal with the HX711 sketch's lines: the banner
                    `Initializing the scale` on every open, then `grams:<x.x>` about 10 Hz
  arm               a simulated xArm 7: the private protocol on the command port (502),
                    real reports (state, mode, joint angles) every 10 ms on the report port
                    (30003); joint-velocity mode drives joint 7, which tilts the container,
                    and register 124 drives the gripper

Stable symlinks to the ptys go to --link-dir (default /tmp/robocap-rig); open them with any
serial library or terminal (`picocom /tmp/robocap-rig/scale`). The official Python SDK
connects with XArmAPI('127.0.0.1', report_type='real').

Faults for reliability tests are flags here or keys of a TOML --config (docs/rig.md lists
them all); every fault schedule is a function of --seed. Flags override the config file.

Examples:
  robocap rig
  robocap rig --command-port 5020 --report-port 30030 --link-dir /tmp/rig2
  robocap rig --drop-bytes 0.001 --stuck-electrode 3 --vanish teensy1@5+2 \\
      --scale-garbage 0.05 --arm-stall-p 0.02 --arm-error 31 --arm-error-after 1.5";

#[derive(Debug, Args)]
pub struct RigArgs {
    /// TOML config (see docs/rig.md); the flags below override its keys.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Address the arm's ports listen on [default: 127.0.0.1].
    #[arg(long, value_name = "IP")]
    pub bind: Option<IpAddr>,
    /// The arm's command port; 0 = any free port [default: 502].
    #[arg(long, value_name = "PORT")]
    pub command_port: Option<u16>,
    /// The arm's report port; 0 = any free port [default: 30003].
    #[arg(long, value_name = "PORT")]
    pub report_port: Option<u16>,
    /// Folder of the symlinks teensy0, teensy1, scale [default: /tmp/robocap-rig].
    #[arg(long, value_name = "DIR")]
    pub link_dir: Option<PathBuf>,
    /// Seed of every fault schedule and of the Teensy clocks.
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Substance in the container (water, rice, lentils, oil, vinegar, ...).
    #[arg(long, value_name = "NAME")]
    pub substance: Option<String>,
    /// Container (pp, pet, glass, paper, ...).
    #[arg(long, value_name = "NAME")]
    pub container: Option<String>,
    /// Grams of substance in the container at start.
    #[arg(long, value_name = "G")]
    pub fill_g: Option<f64>,
    /// Seed of the simulated world (sensor noise, flow).
    #[arg(long, value_name = "N")]
    pub world_seed: Option<u64>,
    /// Stop after S seconds instead of waiting for Ctrl-C.
    #[arg(long, value_name = "S")]
    pub duration: Option<f64>,
    /// Log the world's ground truth every S seconds (0 = never).
    #[arg(long, value_name = "S", default_value_t = 5.0)]
    pub status_every: f64,

    /// Probability that a byte of the Teensys' and the scale's streams is lost.
    #[arg(long, value_name = "P", help_heading = "Faults")]
    pub drop_bytes: Option<f64>,
    /// Probability that a byte of those streams arrives altered.
    #[arg(long, value_name = "P", help_heading = "Faults")]
    pub corrupt_bytes: Option<f64>,
    /// Electrode (0-9) that freezes at its count (repeatable).
    #[arg(long, value_name = "E", help_heading = "Faults")]
    pub stuck_electrode: Vec<usize>,
    /// Electrode (0-9) that reads 65535 (repeatable).
    #[arg(long, value_name = "E", help_heading = "Faults")]
    pub saturated_electrode: Vec<usize>,
    /// When the electrode faults start, seconds.
    #[arg(long, value_name = "S", help_heading = "Faults")]
    pub electrode_faults_from: Option<f64>,
    /// A device that vanishes (pty closed, symlink removed) at AT s for FOR s, then comes
    /// back: DEVICE@AT+FOR with DEVICE teensy0, teensy1 or scale (repeatable).
    #[arg(long, value_name = "DEVICE@AT+FOR", help_heading = "Faults")]
    pub vanish: Vec<String>,
    /// Probability that a scale line is garbage.
    #[arg(long, value_name = "P", help_heading = "Faults")]
    pub scale_garbage: Option<f64>,
    /// The load cell is overloaded at AT s for FOR s: AT+FOR (repeatable).
    #[arg(long, value_name = "AT+FOR", help_heading = "Faults")]
    pub scale_overload: Vec<String>,
    /// Every arm reply held back this long, ms.
    #[arg(long, value_name = "MS", help_heading = "Faults")]
    pub arm_delay_ms: Option<f64>,
    /// Plus up to this much uniform random extra, ms.
    #[arg(long, value_name = "MS", help_heading = "Faults")]
    pub arm_jitter_ms: Option<f64>,
    /// Probability that an arm reply stalls.
    #[arg(long, value_name = "P", help_heading = "Faults")]
    pub arm_stall_p: Option<f64>,
    /// How long a stall lasts, ms [default: 190].
    #[arg(long, value_name = "MS", help_heading = "Faults")]
    pub arm_stall_ms: Option<f64>,
    /// Stalls only from this rig time on, s [default: 0].
    #[arg(long, value_name = "S", help_heading = "Faults")]
    pub arm_stall_from_s: Option<f64>,
    /// Controller error code raised mid-motion (e.g. 31); the arm stops until cleaned.
    #[arg(long, value_name = "CODE", help_heading = "Faults")]
    pub arm_error: Option<u8>,
    /// ... once joint motion has lasted S seconds [default: 0.5].
    #[arg(long, value_name = "S", help_heading = "Faults")]
    pub arm_error_after: Option<f64>,
    /// Arm connections (command and report) are closed S seconds after they open.
    #[arg(long, value_name = "S", help_heading = "Faults")]
    pub arm_drop_after: Option<f64>,
    /// How many connections per port are dropped [default: 1].
    #[arg(long, value_name = "N", help_heading = "Faults")]
    pub arm_drop_count: Option<u32>,
}

/// `AT+FOR` as a window.
fn parse_window(s: &str) -> Result<Window> {
    let (at, len) = s
        .split_once('+')
        .with_context(|| format!("`{s}`: expected AT+FOR, e.g. 5+2"))?;
    let at_s: f64 = at.trim().parse().with_context(|| format!("`{s}`: AT"))?;
    let for_s: f64 = len.trim().parse().with_context(|| format!("`{s}`: FOR"))?;
    Ok(Window { at_s, for_s })
}

/// Deep-merges `over` into `base` (tables key by key, anything else replaced).
fn merge(base: &mut toml::Value, over: toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (b, o) => *b = o,
    }
}

/// The command line's defaults: the real ports and /tmp/robocap-rig.
fn cli_defaults() -> RigConfig {
    RigConfig {
        command_port: 502,
        report_port: 30003,
        link_dir: Some(PathBuf::from("/tmp/robocap-rig")),
        ..RigConfig::default()
    }
}

/// Defaults, then the config file, then the flags.
pub fn build_config(args: &RigArgs) -> Result<RigConfig> {
    let mut cfg = cli_defaults();
    if let Some(path) = &args.config {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let over: toml::Value =
            toml::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
        let mut base = toml::Value::try_from(&cfg).context("serializing the defaults")?;
        merge(&mut base, over);
        cfg = base
            .try_into()
            .with_context(|| format!("reading {}", path.display()))?;
    }
    macro_rules! set {
        ($flag:expr, $field:expr) => {
            if let Some(v) = $flag.clone() {
                $field = v;
            }
        };
    }
    set!(args.bind, cfg.bind);
    set!(args.command_port, cfg.command_port);
    set!(args.report_port, cfg.report_port);
    if let Some(d) = &args.link_dir {
        cfg.link_dir = Some(d.clone());
    }
    set!(args.seed, cfg.seed);
    if let Some(s) = &args.substance {
        cfg.world.substance = Some(s.clone());
    }
    if let Some(c) = &args.container {
        cfg.world.container = Some(c.clone());
    }
    if let Some(f) = args.fill_g {
        cfg.world.fill_g = Some(f);
    }
    if let Some(s) = args.world_seed {
        cfg.world.seed = Some(s);
    }
    let f = &mut cfg.faults;
    for serial in [&mut f.teensy0, &mut f.teensy1] {
        set!(args.drop_bytes, serial.drop_p);
        set!(args.corrupt_bytes, serial.corrupt_p);
    }
    set!(args.drop_bytes, f.scale.drop_p);
    set!(args.corrupt_bytes, f.scale.corrupt_p);
    f.electrodes.stuck.extend(&args.stuck_electrode);
    f.electrodes.saturated.extend(&args.saturated_electrode);
    set!(args.electrode_faults_from, f.electrodes.from_s);
    for v in &args.vanish {
        let (device, window) = v
            .split_once('@')
            .with_context(|| format!("--vanish `{v}`: expected DEVICE@AT+FOR, e.g. teensy1@5+2"))?;
        let window = parse_window(window).context("--vanish")?;
        match device {
            "teensy0" => f.teensy0.vanish.push(window),
            "teensy1" => f.teensy1.vanish.push(window),
            "scale" => f.scale.vanish.push(window),
            other => bail!("--vanish `{v}`: unknown device `{other}` (teensy0, teensy1, scale)"),
        }
    }
    set!(args.scale_garbage, f.scale.garbage_p);
    for w in &args.scale_overload {
        f.scale
            .overload
            .push(parse_window(w).context("--scale-overload")?);
    }
    set!(args.arm_delay_ms, f.arm.reply_delay_ms);
    set!(args.arm_jitter_ms, f.arm.reply_jitter_ms);
    set!(args.arm_stall_p, f.arm.stall_p);
    set!(args.arm_stall_ms, f.arm.stall_ms);
    set!(args.arm_stall_from_s, f.arm.stall_from_s);
    if let Some(code) = args.arm_error {
        f.arm.error_code = Some(code);
    }
    set!(args.arm_error_after, f.arm.error_after_motion_s);
    if let Some(d) = args.arm_drop_after {
        f.arm.drop_after_s = Some(d);
    }
    set!(args.arm_drop_count, f.arm.drop_count);
    cfg.validate()
        .map_err(anyhow::Error::msg)
        .context("rig config")?;
    Ok(cfg)
}

fn describe(rig: &RigHandle) -> String {
    let pty = |p: Option<PathBuf>| {
        p.map(|p| p.display().to_string())
            .unwrap_or_else(|| "(gone)".into())
    };
    format!(
        "robocap rig running (Ctrl-C to stop)\n\
         \x20 teensy0  {} -> {}   17-byte frames, 100 Hz (e0-e4)\n\
         \x20 teensy1  {} -> {}   17-byte frames, 100 Hz (e5-e9)\n\
         \x20 scale    {} -> {}   `grams:` lines, ~10 Hz (57600 baud)\n\
         \x20 arm      commands {}   reports {} every 10 ms",
        rig.teensy_path(0).display(),
        pty(rig.teensy_pty(0)),
        rig.teensy_path(1).display(),
        pty(rig.teensy_pty(1)),
        rig.scale_path().display(),
        pty(rig.scale_pty()),
        rig.command_addr(),
        rig.report_addr(),
    )
}

fn log_truth(rig: &RigHandle) {
    let t = rig.truth();
    tracing::info!(
        t_s = format!("{:.1}", t.t_s),
        poured_g = format!("{:.1}", t.poured_g),
        in_flight_g = format!("{:.1}", t.in_flight_g),
        remaining_g = format!("{:.1}", t.remaining_g),
        wrist_deg = format!("{:.1}", t.wrist_angle_rad.to_degrees()),
        gripper_mm = format!("{:.1}", t.gripper_opening_mm),
        state = t.arm_state,
        mode = t.arm_mode,
        error = t.error_code,
        "rig"
    );
}

pub fn run(args: RigArgs) -> Result<()> {
    let cfg = build_config(&args)?;
    if let Some(d) = args.duration {
        if !(d.is_finite() && d >= 0.0) {
            bail!("--duration {d}: must be >= 0");
        }
    }
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())
            .with_context(|| format!("installing the handler of signal {sig}"))?;
    }
    let rig = Rig::start(cfg).context("starting the rig")?;
    println!("{}", describe(&rig));
    let started = Instant::now();
    let mut last_status = Instant::now();
    while !stop.load(Ordering::Relaxed) {
        if args
            .duration
            .is_some_and(|d| started.elapsed().as_secs_f64() >= d)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
        if args.status_every > 0.0 && last_status.elapsed().as_secs_f64() >= args.status_every {
            last_status = Instant::now();
            log_truth(&rig);
        }
    }
    log_truth(&rig);
    let w = rig.world_stats();
    tracing::info!(
        steps = w.steps,
        late_steps = w.late_steps,
        max_lag_ms = format!("{:.1}", w.max_lag_us as f64 / 1e3),
        sample_overflows = w.sample_overflows,
        "rig world thread"
    );
    for (name, d) in [
        ("teensy0", Device::Teensy0),
        ("teensy1", Device::Teensy1),
        ("scale", Device::Scale),
        ("arm-command", Device::ArmCommand),
        ("arm-report", Device::ArmReport),
    ] {
        let c = rig.link_stats(d);
        tracing::info!(
            device = name,
            units = c.units,
            written = c.written_bytes,
            unread = c.unread_bytes,
            dropped = c.dropped_bytes,
            corrupted = c.corrupted_bytes,
            vanishes = c.vanishes,
            stalls = c.stalls,
            stalled_units = c.stalled_units,
            longest_stall_ms = format!("{:.0}", c.longest_stall_us as f64 / 1e3),
            garbage_bursts = c.garbage_bursts,
            inserted = c.inserted_bytes,
            overwritten = c.overwritten_bytes,
            batches = c.batches,
            cuts = c.cuts,
            "rig link"
        );
    }
    rig.stop().context("stopping the rig")?;
    println!("robocap rig stopped");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Wrap {
        #[command(flatten)]
        args: RigArgs,
    }

    fn cfg(argv: &[&str]) -> Result<RigConfig> {
        let mut full = vec!["rig"];
        full.extend_from_slice(argv);
        build_config(&Wrap::try_parse_from(full).unwrap().args)
    }

    #[test]
    fn flags_override_the_config_file_over_the_defaults() {
        let c = cfg(&[]).unwrap();
        assert_eq!((c.command_port, c.report_port), (502, 30003));
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("rig.toml");
        std::fs::write(
            &file,
            "report_port = 31000\n[faults.arm]\nstall_p = 0.5\n[faults.teensy1]\ndrop_p = 0.2\n",
        )
        .unwrap();
        let f = file.to_str().unwrap();
        let c = cfg(&[
            "--config",
            f,
            "--arm-stall-ms",
            "250",
            "--vanish",
            "teensy1@5+2",
        ])
        .unwrap();
        assert_eq!(
            (c.command_port, c.report_port),
            (502, 31000),
            "file over defaults"
        );
        assert_eq!(c.faults.arm.stall_p, 0.5);
        assert_eq!(c.faults.arm.stall_ms, 250.0);
        assert_eq!(c.faults.teensy1.drop_p, 0.2);
        assert_eq!(
            c.faults.teensy1.vanish,
            vec![Window {
                at_s: 5.0,
                for_s: 2.0
            }]
        );
        let e = cfg(&["--vanish", "arm@1+1"]).unwrap_err();
        assert!(format!("{e:#}").contains("unknown device"), "{e:#}");
        let e = cfg(&["--stuck-electrode", "12"]).unwrap_err();
        assert!(format!("{e:#}").contains("electrode 12"), "{e:#}");
    }
}
