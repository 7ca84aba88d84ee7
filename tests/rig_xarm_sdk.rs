//! The official xArm Python SDK (`xarm-python-sdk`) against the rig's simulated arm:
//! `tests/xarm_sdk_interop.py` connects, enables motion, sets mode 4 and state 0, sends joint
//! velocities, reads joint angles and state, watches joint 7 move and stop, and drives the
//! gripper through register 124.
//!
//! The SDK takes only an address (ports 502 and 30003 are fixed), so the rig binds
//! 127.0.0.x:502 and :30003 with x drawn per run (2..=250), retrying another x if taken, so
//! parallel runs do not collide. Binding port 502 needs root (or CAP_NET_BIND_SERVICE).
//!
//! Python: see `tests/python_env` (`ROBOCAP_PYTHON`, else the project venv `target/pyenv`).

use std::io::Read;
use std::net::{IpAddr, Ipv4Addr};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

mod python_env;

use robocap::rig::{Rig, RigConfig, RigError, RigHandle};

fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// A rig on 127.0.0.x:502 / :30003 for a per-run x.
fn start_on_fixed_ports() -> RigHandle {
    let nanos = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .subsec_nanos();
    let mut x = (std::process::id() ^ nanos) % 249;
    for _ in 0..8 {
        let cfg = RigConfig {
            bind: IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2 + x as u8)),
            command_port: 502,
            report_port: 30003,
            ..RigConfig::default()
        };
        match Rig::start(cfg) {
            Ok(rig) => return rig,
            Err(RigError::Io { source, .. }) if source.kind() == std::io::ErrorKind::AddrInUse => {
                x = (x + 37) % 249;
            }
            Err(e) => panic!("starting the rig on 127.0.0.{}:502: {e}", 2 + x),
        }
    }
    panic!("no free 127.0.0.x:502 after 8 tries");
}

#[test]
fn the_official_python_sdk_drives_the_simulated_arm() {
    let python = python_env::python_with("xarm.wrapper");
    let rig = start_on_fixed_ports();
    let host = rig.command_addr().ip().to_string();
    let script = manifest_dir().join("tests").join("xarm_sdk_interop.py");
    let mut child = Command::new(&python)
        .arg(&script)
        .arg(&host)
        .current_dir(std::env::temp_dir())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("run {}: {e}", python.display()));
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait for python") {
            break Some(s);
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut out = String::new();
    let mut err = String::new();
    child
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut out)
        .unwrap();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    let shown = format!("--- stdout\n{out}--- stderr\n{err}");
    let status = status.unwrap_or_else(|| panic!("the SDK script timed out after 60 s\n{shown}"));
    assert!(
        status.success(),
        "the SDK script failed ({status})\n{shown}"
    );
    let last = out.lines().last().unwrap_or_default();
    assert!(last.starts_with("OK "), "{shown}");
    // The world saw it: the wrist tilted 0.3 rad and then 0.15 rad more.
    let t = rig.truth();
    assert!(
        (t.wrist_angle_rad - 0.45).abs() < 0.05,
        "wrist at {} rad\n{shown}",
        t.wrist_angle_rad
    );
    assert_eq!(t.arm_state, 4);
    rig.stop().unwrap();
}
