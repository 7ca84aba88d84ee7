//! `robocap rig` as a process: it prints its devices, serves them, and on SIGTERM (or
//! SIGINT) stops cleanly, removing its symlinks.

mod rig_support;

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use rig_support::*;

/// Kills the child (by its pid) if the test fails before it stopped it.
struct Reap(std::process::Child);

impl Drop for Reap {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
}

#[test]
fn the_cli_prints_its_devices_serves_them_and_stops_on_sigterm() {
    let dir = tempfile::tempdir().unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args([
            "rig",
            "--command-port",
            "0",
            "--report-port",
            "0",
            "--link-dir",
        ])
        .arg(dir.path())
        .args(["--status-every", "0", "--stuck-electrode", "2"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn robocap rig");
    let mut child = Reap(child);
    let mut lines = BufReader::new(child.0.stdout.take().unwrap()).lines();
    let mut shown = Vec::new();
    for _ in 0..5 {
        shown.push(lines.next().expect("a line").expect("utf-8"));
    }
    let text = shown.join("\n");
    assert!(text.contains("robocap rig running"), "{text}");
    for name in ["teensy0", "teensy1", "scale"] {
        let link = dir.path().join(name);
        assert!(text.contains(&link.display().to_string()), "{text}");
        assert!(std::fs::read_link(&link).is_ok(), "{name} symlink");
    }
    // The arm's ports as printed: "commands <addr>   reports <addr> every 10 ms".
    let arm = shown
        .iter()
        .find(|l| l.trim_start().starts_with("arm"))
        .unwrap();
    let words: Vec<&str> = arm.split_whitespace().collect();
    let command: std::net::SocketAddr = words[2].parse().expect("command address");
    let mut client = ArmClient::connect(command);
    assert_eq!(client.state(), 4);

    // The devices stream; the stuck electrode flag took effect.
    let mut port = open_serial(&dir.path().join("teensy0"), 115_200);
    let (bytes, _) = read_for(&mut *port, Duration::from_millis(300));
    let (frames, _) = decode_teensy(&bytes);
    assert!(frames.len() >= 20);
    assert!(frames.iter().all(|f| f.counts[2] == frames[0].counts[2]));
    drop(port);
    drop(client);

    // SAFETY: `kill` takes plain integers; the pid is the child this test spawned and has not
    // reaped yet.
    let r = unsafe { libc::kill(child.0.id() as libc::pid_t, libc::SIGTERM) };
    assert_eq!(r, 0);
    let deadline = Instant::now() + Duration::from_secs(5);
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "robocap rig did not stop on SIGTERM"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(status.success(), "{status}");
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    assert!(rest.iter().any(|l| l.contains("stopped")), "{rest:?}");
    for name in ["teensy0", "teensy1", "scale"] {
        assert!(
            std::fs::symlink_metadata(dir.path().join(name)).is_err(),
            "{name} left behind"
        );
    }
}

#[test]
fn a_bad_flag_fails_with_a_message_naming_it() {
    let out = Command::new(env!("CARGO_BIN_EXE_robocap"))
        .args(["rig", "--command-port", "0", "--report-port", "0"])
        .args(["--scale-garbage", "1.5"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("faults.scale.garbage_p"), "{err}");
}
