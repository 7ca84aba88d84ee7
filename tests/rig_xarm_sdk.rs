//! The official xArm Python SDK (`xarm-python-sdk`) against the rig's simulated arm:
//! `tests/xarm_sdk_interop.py` connects, enables motion, sets mode 4 and state 0, sends joint
//! velocities, reads joint angles and state, watches joint 7 move and stop, and drives the
//! gripper through register 124.
//!
//! The SDK takes only an address (ports 502 and 30003 are fixed), so the rig binds
//! 127.0.0.x:502 and :30003 with x drawn per run (2..=250), retrying another x if taken, so
//! parallel runs do not collide. Binding port 502 needs root (or CAP_NET_BIND_SERVICE).
//!
//! Python: `ROBOCAP_PYTHON` if set, else the venv `target/pyenv` (created with
//! `python3 -m venv` if absent, as `tests/pwp_numpy_reference.rs` does, under the same lock
//! file `target/pyenv.lock`); `xarm-python-sdk` is pip-installed into the project venv when
//! missing. An interpreter elsewhere must already have it.

use std::fs::OpenOptions;
use std::io::Read;
use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant, SystemTime};

use robocap::rig::{Rig, RigConfig, RigError, RigHandle};

fn manifest_dir() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// Holds `target/pyenv.lock` (created with `create_new`: one holder across processes) and
/// removes it on drop.
struct LockFile(PathBuf);

impl LockFile {
    fn acquire(path: &Path) -> LockFile {
        let deadline = Instant::now() + Duration::from_secs(15 * 60);
        loop {
            match OpenOptions::new().write(true).create_new(true).open(path) {
                Ok(_) => return LockFile(path.to_owned()),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    let age = std::fs::metadata(path)
                        .and_then(|m| m.modified())
                        .ok()
                        .and_then(|t| SystemTime::now().duration_since(t).ok());
                    if age.is_some_and(|a| a > Duration::from_secs(10 * 60)) {
                        let _ = std::fs::remove_file(path);
                        continue;
                    }
                    assert!(
                        Instant::now() < deadline,
                        "timed out waiting for {}; remove it if no test is running",
                        path.display()
                    );
                    std::thread::sleep(Duration::from_millis(200));
                }
                Err(e) => panic!("cannot create {}: {e}", path.display()),
            }
        }
    }
}

impl Drop for LockFile {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

fn has_sdk(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import xarm.wrapper"])
        .output()
        .is_ok_and(|o| o.status.success())
}

fn run_setup(cmd: &mut Command) -> Result<(), String> {
    let shown = format!("{cmd:?}");
    let out = cmd.output().map_err(|e| format!("{shown}: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "{shown} failed ({}):\n{}{}",
            out.status,
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        ))
    }
}

/// The interpreter to run the SDK with.
fn python() -> PathBuf {
    let target = manifest_dir().join("target");
    let venv = target.join("pyenv");
    let venv_python = venv.join("bin").join("python");
    let explicit = std::env::var_os("ROBOCAP_PYTHON").map(PathBuf::from);
    let python = explicit.clone().unwrap_or_else(|| venv_python.clone());
    if python.exists() && has_sdk(&python) {
        return python;
    }
    // A venv's `bin/python` is a symlink to the base interpreter: compare its folder.
    let is_project_venv = |p: &Path| {
        let dir = p.parent().and_then(|d| d.canonicalize().ok());
        match (dir, venv.canonicalize()) {
            (Some(d), Ok(v)) => d.starts_with(v),
            _ => false,
        }
    };
    if let Some(p) = &explicit {
        if !is_project_venv(p) {
            panic!(
                "ROBOCAP_PYTHON={} cannot `import xarm.wrapper`: install the official SDK into it \
                 (`{} -m pip install xarm-python-sdk`) or unset ROBOCAP_PYTHON to use the \
                 project venv target/pyenv",
                p.display(),
                p.display()
            );
        }
    }
    std::fs::create_dir_all(&target).expect("create target/");
    let _lock = LockFile::acquire(&target.join("pyenv.lock"));
    if venv_python.exists() && has_sdk(&venv_python) {
        return venv_python;
    }
    let created = (|| {
        let mut packages = vec!["xarm-python-sdk"];
        if !venv_python.exists() {
            run_setup(Command::new("python3").arg("-m").arg("venv").arg(&venv))?;
            // The numpy reference test needs these in the same venv.
            packages.extend(["numpy", "safetensors"]);
        }
        run_setup(
            Command::new(&venv_python)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                ])
                .args(&packages),
        )?;
        if has_sdk(&venv_python) {
            Ok(())
        } else {
            Err(format!(
                "{} still cannot import xarm.wrapper",
                venv_python.display()
            ))
        }
    })();
    if let Err(e) = created {
        panic!(
            "could not set up the Python venv {} with xarm-python-sdk:\n{e}\n\
             Set ROBOCAP_PYTHON to a Python 3 that has `xarm-python-sdk` installed, or delete {} \
             and retry.",
            venv.display(),
            venv.display()
        );
    }
    venv_python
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
    let python = python();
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
