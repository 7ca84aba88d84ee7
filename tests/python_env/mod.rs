//! The Python interpreter of the tests that run Python (the numpy reference forward, the
//! official xArm SDK against the simulated arm): `ROBOCAP_PYTHON` if set, otherwise the project
//! venv `target/pyenv`, created on first use with every package the project's Python tests need
//! (the same list `.ci/run` installs). Creation is serialized across test processes by the lock
//! file `target/pyenv.lock`.
#![allow(dead_code)]

use std::fs::OpenOptions;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant, SystemTime};

/// Every PyPI package of the project's Python tests.
pub const PACKAGES: [&str; 3] = ["numpy", "safetensors", "xarm-python-sdk"];

/// Holds the lock file (created with `create_new`, so one holder across processes and threads)
/// and removes it on drop, also when the holder panics.
struct LockFile(PathBuf);

impl LockFile {
    fn acquire(path: &Path) -> LockFile {
        let deadline = Instant::now() + Duration::from_secs(15 * 60);
        loop {
            match OpenOptions::new().write(true).create_new(true).open(path) {
                Ok(_) => return LockFile(path.to_owned()),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {
                    // A holder killed outright leaves the file behind; creating the venv takes
                    // well under ten minutes, so an older lock is stale.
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

fn can_import(python: &Path, imports: &str) -> bool {
    Command::new(python)
        .args(["-c", &format!("import {imports}")])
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

/// An interpreter that can `import <imports>` (e.g. `"numpy, safetensors.numpy"`).
///
/// # Panics
/// With instructions, when `ROBOCAP_PYTHON` lacks the modules or the venv cannot be made.
pub fn python_with(imports: &str) -> PathBuf {
    if let Some(p) = std::env::var_os("ROBOCAP_PYTHON").map(PathBuf::from) {
        assert!(
            can_import(&p, imports),
            "ROBOCAP_PYTHON={} cannot `import {imports}`: install {PACKAGES:?} into it \
             (`{} -m pip install ...`) or unset ROBOCAP_PYTHON to use the project venv target/pyenv",
            p.display(),
            p.display()
        );
        return p;
    }
    let target = Path::new(env!("CARGO_MANIFEST_DIR")).join("target");
    let venv = target.join("pyenv");
    let python = venv.join("bin").join("python");
    if python.exists() && can_import(&python, imports) {
        return python;
    }
    std::fs::create_dir_all(&target).expect("create target/");
    let _lock = LockFile::acquire(&target.join("pyenv.lock"));
    // Another test may have finished the venv while this one waited for the lock.
    if python.exists() && can_import(&python, imports) {
        return python;
    }
    let created = (|| {
        if !python.exists() {
            run_setup(Command::new("python3").arg("-m").arg("venv").arg(&venv))?;
        }
        run_setup(
            Command::new(&python)
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                ])
                .args(PACKAGES),
        )?;
        if can_import(&python, imports) {
            Ok(())
        } else {
            Err(format!(
                "{} still cannot import {imports}",
                python.display()
            ))
        }
    })();
    if let Err(e) = created {
        panic!(
            "could not set up the Python venv {} with {PACKAGES:?}:\n{e}\n\
             Set ROBOCAP_PYTHON to a Python 3 interpreter that has them, or delete {} and retry.",
            venv.display(),
            venv.display()
        );
    }
    python
}
