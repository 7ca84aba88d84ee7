//! `robocap soak`: many live pours back to back on the in-process virtual rig, each through the
//! real ptys and TCP exactly as `robocap pour` without --config, with a summary at the end.

use crate::pour::{load_rig_config, start_load, start_virtual_rig, VirtualRig, VirtualRigSpec};
use anyhow::{bail, Context, Result};
use clap::Args;
use robocap::live::session::{run_pour_with, PourJob, PourPolicy, PourReport};
use robocap::rig::Device;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

pub const ABOUT: &str =
    "Run many live pours back to back on the virtual rig (faults, load) and summarize them";

pub const LONG_ABOUT: &str = "\
Run N live pours back to back on the virtual rig, each exactly as `robocap pour` without
--config runs one: a fresh in-process rig (pty Teensys, pty scale, the simulated xArm 7 on
loopback TCP), the real serial and TCP readers, the 100 Hz control thread, the recorder. It is
how to find out whether robocap stays dependable over hours on a busy PC: whether every pour
ends (done, or aborted for a stated fault) and is kept, whether the error stays put, and
whether memory grows.

Pour i (from 0) pours a target of 50, 75, 100, 125 g (cycling) of water, vinegar, oil, rice,
lentils (cycling; or always --substance) with seed --seed + i, as trial soak-<i>-<substance>.
Every trial and report goes into one pour dataset, --out (default runs/soak-<unix seconds>),
whatever the outcome. A pour that fails (an error, or no trial or report written) is a LOST
trial: it is logged and the series goes on.

Per pour, one line on stderr: outcome, fault, target, scale and true grams, the error against
the true grams, the process's resident memory (VmRSS). At the end, on stdout: pours, done,
aborted (by kind of fault), failed, the mean |true - target| over done pours (overall and per
substance), and RSS after the warm-up pour(s) and at the end; the same as JSON in
<out>/soak.json. The exit code is non-zero when any trial was lost.

Faults come from a rig TOML (--rig-config, the keys of `robocap rig --config`, docs/rig.md):
Teensy delivery stalls, garbage bursts in frames, batched scale lines, arm stops, a tilted
start, byte faults, vanishing devices. --load N adds N busy threads at nice 0, pinned round-
robin over every core, for the whole series. Ctrl-C ends the pour under way (it is kept as
aborted) and the series.

Examples:
  robocap soak --pours 20
  robocap soak --minutes 60 --load 2 --rig-config faults.toml --out /tmp/soak
  robocap soak --pours 10 --substance rice --seed 100";

/// What the series cycles through.
const TARGETS_G: [f64; 4] = [50.0, 75.0, 100.0, 125.0];
const SUBSTANCES: [&str; 5] = ["water", "vinegar", "oil", "rice", "lentils"];

#[derive(Debug, Args)]
pub struct SoakArgs {
    /// Pours to run [default: 10 unless --minutes].
    #[arg(long, value_name = "N", conflicts_with = "minutes")]
    pub pours: Option<usize>,
    /// Start new pours until this many minutes have passed.
    #[arg(long, value_name = "M")]
    pub minutes: Option<f64>,
    /// Busy threads at nice 0 (pinned round-robin over every core) during the whole series.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub load: usize,
    /// A rig TOML with faults and world settings (as `robocap rig --config`).
    #[arg(long, value_name = "FILE")]
    pub rig_config: Option<PathBuf>,
    /// Seed of pour 0; pour i uses seed + i (rig faults and world).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Always this substance instead of cycling water, vinegar, oil, rice, lentils.
    #[arg(long, value_name = "S")]
    pub substance: Option<String>,
    /// Grams in the container [default: the rig config's, else 150].
    #[arg(long, value_name = "G")]
    pub fill: Option<f64>,
    /// The pour dataset every trial goes into [default: runs/soak-<unix seconds>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Pours before the memory baseline is taken (RSS after them is the reference).
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub warmup: usize,
    /// Pin the control thread to this core (default: the last core).
    #[arg(long)]
    pub core: Option<usize>,
    /// SCHED_FIFO priority of the control thread (0: none).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
}

/// One pour of the series, as the summary keeps it.
#[derive(Debug, Clone, Serialize)]
struct PourLine {
    index: usize,
    id: String,
    substance: String,
    target_g: f64,
    seed: u64,
    /// `done`, `aborted`, ... or `lost`.
    outcome: String,
    fault: Option<String>,
    /// The fault's kind: its text with the numbers taken out.
    fault_kind: Option<String>,
    measured_g: Option<f64>,
    true_g: Option<f64>,
    /// true - target, g.
    error_g: Option<f64>,
    /// Why the trial counts as lost.
    lost: Option<String>,
    rss_kb: Option<u64>,
    seconds: f64,
    /// Where every byte of both Teensy lines went, when garbage was injected.
    garbage: Option<GarbageAccount>,
}

/// Every byte of both Teensy lines of one pour, from the rig's side and the decoders'.
///
/// The rig wrote `written` bytes into the ptys: real frames and the garbage bursts it
/// inserted (`unread` more it discarded while no reader had the port open). The decoders
/// turned them into `17 x (frames + untrusted)` plus `dropped`; `unaccounted` is the rest:
/// what a decoder still held, or the pty still buffered, when the reader stopped.
#[derive(Debug, Clone, Copy, Default, Serialize)]
struct GarbageAccount {
    bursts: u64,
    inserted: u64,
    overwritten: u64,
    written: u64,
    unread: u64,
    frames: u64,
    untrusted: u64,
    dropped: u64,
    /// Samples the controller rejected as implausible (overwritten counts get here).
    rejected: u64,
    unaccounted: i64,
}

impl GarbageAccount {
    fn of(rig: &[robocap::rig::LinkCounts; 2], r: &PourReport) -> GarbageAccount {
        let mut a = GarbageAccount::default();
        for (link, t) in rig.iter().zip(&r.teensy) {
            a.bursts += link.garbage_bursts;
            a.inserted += link.inserted_bytes;
            a.overwritten += link.overwritten_bytes;
            a.written += link.written_bytes;
            a.unread += link.unread_bytes;
            a.frames += t.counts.frames;
            a.untrusted += t.counts.frames_untrusted;
            a.dropped += t.counts.bytes_dropped;
        }
        if let Some(o) = &r.outcome_detail {
            a.rejected = o.jaws.iter().map(|j| j.rejected).sum();
        }
        let frame = robocap::proto::teensy::FRAME_LEN as i64;
        a.unaccounted =
            a.written as i64 - frame * (a.frames + a.untrusted) as i64 - a.dropped as i64;
        a
    }

    fn add(&mut self, o: &GarbageAccount) {
        self.bursts += o.bursts;
        self.inserted += o.inserted;
        self.overwritten += o.overwritten;
        self.written += o.written;
        self.unread += o.unread;
        self.frames += o.frames;
        self.untrusted += o.untrusted;
        self.dropped += o.dropped;
        self.rejected += o.rejected;
        self.unaccounted += o.unaccounted;
    }
}

#[derive(Debug, Serialize)]
struct Summary {
    format: &'static str,
    pours: usize,
    done: usize,
    aborted: usize,
    aborted_by_fault: BTreeMap<String, usize>,
    other_outcomes: BTreeMap<String, usize>,
    failed: usize,
    mean_abs_error_g: Option<f64>,
    mean_abs_error_g_by_substance: BTreeMap<String, f64>,
    rss_after_warmup_kb: Option<u64>,
    rss_end_kb: Option<u64>,
    seconds: f64,
    load_threads: usize,
    rig_config: Option<PathBuf>,
    seed: u64,
    out: PathBuf,
    /// Both Teensy lines' bytes over the series (pours with garbage injected).
    garbage: Option<GarbageAccount>,
    trials: Vec<PourLine>,
}

/// VmRSS of this process, kB.
fn rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
}

/// A fault's text with its numbers replaced by `#`, so faults of one kind count together.
fn fault_kind(fault: &str) -> String {
    let mut out = String::with_capacity(fault.len());
    let mut in_number = false;
    for c in fault.chars() {
        if c.is_ascii_digit() || (in_number && c == '.') {
            if !in_number {
                out.push('#');
            }
            in_number = true;
        } else {
            in_number = false;
            out.push(c);
        }
    }
    out
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn mb(kb: Option<u64>) -> String {
    kb.map_or("-".into(), |k| format!("{:.1} MB", k as f64 / 1024.0))
}

pub fn run(args: SoakArgs) -> Result<()> {
    if let Some(m) = args.minutes {
        if !(m.is_finite() && m > 0.0) {
            bail!("--minutes {m}: must be a positive number");
        }
    }
    let pours = match (args.pours, args.minutes) {
        (Some(0), _) => bail!("--pours 0: nothing to run"),
        (Some(n), _) => Some(n),
        (None, Some(_)) => None,
        (None, None) => Some(10),
    };
    let interrupt = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, interrupt.clone()).context("installing Ctrl-C")?;
    }
    let rig_config = load_rig_config(args.rig_config.as_deref())?;
    let out = match &args.out {
        Some(o) => o.clone(),
        None => {
            let secs = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.as_secs());
            PathBuf::from(format!("runs/soak-{secs}"))
        }
    };
    std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
    println!(
        "robocap soak: {} on the virtual rig{}, {} busy threads, out {}",
        match (pours, args.minutes) {
            (Some(n), _) => format!("{n} pours"),
            (None, Some(m)) => format!("pours for {m} min"),
            (None, None) => unreachable!(),
        },
        args.rig_config
            .as_ref()
            .map_or(String::new(), |p| format!(" with {}", p.display())),
        args.load,
        out.display()
    );
    let load = start_load(args.load)?;

    let started = Instant::now();
    let mut lines: Vec<PourLine> = Vec::new();
    let mut rss_after_warmup = None;
    for i in 0.. {
        if pours.is_some_and(|n| i >= n)
            || args
                .minutes
                .is_some_and(|m| started.elapsed().as_secs_f64() >= m * 60.0)
            || interrupt.load(Ordering::Relaxed)
        {
            break;
        }
        let substance = args
            .substance
            .clone()
            .unwrap_or_else(|| SUBSTANCES[i % SUBSTANCES.len()].to_owned());
        let target_g = TARGETS_G[i % TARGETS_G.len()];
        let seed = args.seed.wrapping_add(i as u64);
        let id = format!("soak-{i:04}-{substance}-{target_g:.0}g");
        let t0 = Instant::now();
        let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            one_pour(
                &args,
                rig_config.clone(),
                &out,
                &id,
                &substance,
                target_g,
                seed,
                &interrupt,
            )
        }))
        .unwrap_or_else(|panic| {
            let what = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "a panic".into());
            Err(anyhow::anyhow!("panicked: {what}"))
        });
        let mut line = PourLine {
            index: i,
            id: id.clone(),
            substance: substance.clone(),
            target_g,
            seed,
            outcome: "lost".into(),
            fault: None,
            fault_kind: None,
            measured_g: None,
            true_g: None,
            error_g: None,
            lost: None,
            rss_kb: None,
            seconds: 0.0,
            garbage: None,
        };
        match result {
            Ok((r, links)) => {
                line.garbage = links
                    .filter(|l| l.iter().any(|l| l.garbage_bursts > 0))
                    .map(|l| GarbageAccount::of(&l, &r));
                line.outcome = r.outcome.clone();
                line.fault_kind = r.fault.as_deref().map(fault_kind);
                line.fault = r.fault.clone();
                line.measured_g = r.measured_g;
                line.true_g = r.true_g;
                line.error_g = r.true_g.map(|t| t - r.target_g);
                line.lost = not_kept(&r);
                if line.lost.is_some() {
                    line.outcome = "lost".into();
                }
            }
            Err(e) => line.lost = Some(format!("{e:#}")),
        }
        line.seconds = t0.elapsed().as_secs_f64();
        line.rss_kb = rss_kb();
        if i + 1 == args.warmup.max(1) {
            rss_after_warmup = line.rss_kb;
        }
        let g = |v: Option<f64>| v.map_or("-".to_owned(), |v| format!("{v:.1} g"));
        eprintln!(
            "soak {}{} {} | {} {:.0} g | scale {} true {} | error {} | fault {} | RSS {} | {:.1} s",
            i + 1,
            pours.map_or(String::new(), |n| format!("/{n}")),
            line.outcome,
            substance,
            target_g,
            g(line.measured_g),
            g(line.true_g),
            line.error_g.map_or("-".into(), |e| format!("{e:+.1} g")),
            line.fault.as_deref().unwrap_or("-"),
            mb(line.rss_kb),
            line.seconds,
        );
        if let Some(why) = &line.lost {
            eprintln!("  LOST {id}: {why}");
        }
        lines.push(line);
    }
    let iterations = load.map(|l| l.stop());

    let summary = summarize(&args, lines, rss_after_warmup, started, out.clone());
    print_summary(&summary, iterations.as_deref());
    let path = out.join("soak.json");
    std::fs::write(&path, serde_json::to_string_pretty(&summary)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    println!("  summary {}", path.display());
    if summary.failed > 0 {
        bail!(
            "{} of {} trials lost (not run to a written trial and report)",
            summary.failed,
            summary.pours
        );
    }
    Ok(())
}

/// One pour on a fresh rig; the rig is stopped whatever happened.
#[allow(clippy::too_many_arguments)]
fn one_pour(
    args: &SoakArgs,
    rig_config: robocap::rig::RigConfig,
    out: &Path,
    id: &str,
    substance: &str,
    target_g: f64,
    seed: u64,
    interrupt: &Arc<AtomicBool>,
) -> Result<(PourReport, Option<[robocap::rig::LinkCounts; 2]>)> {
    let VirtualRig { rig, setup, .. } = start_virtual_rig(VirtualRigSpec {
        rig_config,
        seed,
        substance: substance.to_owned(),
        fill_g: args.fill,
        initial_opening_mm: None,
        core: args.core,
        priority: args.priority,
        out: out.to_owned(),
    })?;
    let job = PourJob {
        target_g,
        substance: substance.to_owned(),
        fill_g: args.fill,
        id: Some(id.to_owned()),
        stop_at_estimate_g: None,
    };
    let truth = || {
        let t = rig.truth();
        t.poured_g + t.in_flight_g
    };
    let report = run_pour_with(
        &setup,
        &job,
        &PourPolicy::Owe,
        interrupt.clone(),
        Some(&truth),
    );
    let links = [Device::Teensy0, Device::Teensy1].map(|d| rig.live_link_stats(d));
    let stopped = rig.stop().context("stopping the virtual rig");
    let report = report?;
    stopped?;
    // Read after the rig stopped: the endpoints have counted what no reader took.
    Ok((report, Some(links.map(|l| l.counts()))))
}

/// Why a pour that ran does not count as kept: no trial, no meta.json, no report.
fn not_kept(r: &PourReport) -> Option<String> {
    let Some(trial) = &r.trial_dir else {
        return Some("no trial was written".into());
    };
    for f in ["meta.json", "capacitance.csv"] {
        if !trial.join(f).is_file() {
            return Some(format!("{} is missing", trial.join(f).display()));
        }
    }
    if !r.report.is_file() {
        return Some(format!("{} is missing", r.report.display()));
    }
    None
}

fn summarize(
    args: &SoakArgs,
    trials: Vec<PourLine>,
    rss_after_warmup_kb: Option<u64>,
    started: Instant,
    out: PathBuf,
) -> Summary {
    let mut aborted_by_fault = BTreeMap::new();
    let mut other_outcomes = BTreeMap::new();
    let (mut done, mut aborted, mut failed) = (0, 0, 0);
    let mut errors = Vec::new();
    let mut by_substance: BTreeMap<String, Vec<f64>> = BTreeMap::new();
    for t in &trials {
        match t.outcome.as_str() {
            "lost" => failed += 1,
            "done" => {
                done += 1;
                if let Some(e) = t.error_g {
                    errors.push(e.abs());
                    by_substance
                        .entry(t.substance.clone())
                        .or_default()
                        .push(e.abs());
                }
            }
            "aborted" => {
                aborted += 1;
                let kind = t
                    .fault_kind
                    .clone()
                    .unwrap_or_else(|| "no fault named".into());
                *aborted_by_fault.entry(kind).or_insert(0) += 1;
            }
            other => *other_outcomes.entry(other.to_owned()).or_insert(0) += 1,
        }
    }
    Summary {
        format: "robocap-soak/1",
        pours: trials.len(),
        done,
        aborted,
        aborted_by_fault,
        other_outcomes,
        failed,
        mean_abs_error_g: mean(&errors),
        mean_abs_error_g_by_substance: by_substance
            .into_iter()
            .filter_map(|(s, v)| mean(&v).map(|m| (s, m)))
            .collect(),
        rss_after_warmup_kb,
        rss_end_kb: rss_kb(),
        seconds: started.elapsed().as_secs_f64(),
        load_threads: args.load,
        rig_config: args.rig_config.clone(),
        seed: args.seed,
        out,
        garbage: trials.iter().filter_map(|t| t.garbage.as_ref()).fold(
            None,
            |acc: Option<GarbageAccount>, g| {
                let mut acc = acc.unwrap_or_default();
                acc.add(g);
                Some(acc)
            },
        ),
        trials,
    }
}

fn print_summary(s: &Summary, load_iterations: Option<&[u64]>) {
    println!(
        "  pours {} | done {} | aborted {} | failed (lost) {} | {:.0} s",
        s.pours, s.done, s.aborted, s.failed, s.seconds
    );
    for (kind, n) in &s.aborted_by_fault {
        println!("  aborted {n} x {kind}");
    }
    for (outcome, n) in &s.other_outcomes {
        println!("  {outcome} {n}");
    }
    match s.mean_abs_error_g {
        Some(e) => println!("  mean |true - target| over done pours {e:.2} g"),
        None => println!("  mean |true - target| over done pours -"),
    }
    for (sub, e) in &s.mean_abs_error_g_by_substance {
        println!("    {sub:<8} {e:.2} g");
    }
    if let Some(g) = &s.garbage {
        println!(
            "  garbage: {} bursts, {} bytes inserted and {} overwritten; of the {} bytes written \
             the decoders made {} frames, discarded {} frames as untrusted and dropped {} bytes; \
             {} more were written while no reader had the port open; {} unaccounted (what the \
             decoders held when they stopped); the controller rejected {} samples",
            g.bursts,
            g.inserted,
            g.overwritten,
            g.written,
            g.frames,
            g.untrusted,
            g.dropped,
            g.unread,
            g.unaccounted,
            g.rejected
        );
    }
    println!(
        "  RSS after warm-up {} | at the end {}",
        mb(s.rss_after_warmup_kb),
        mb(s.rss_end_kb)
    );
    if let Some(it) = load_iterations {
        let total: u64 = it.iter().sum();
        println!(
            "  load: {} threads, {:.2e} iterations",
            it.len(),
            total as f64
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fault_kinds_leave_the_numbers_out() {
        assert_eq!(
            fault_kind("no frame from jaw 1 (Teensy 1) for 52 ms"),
            "no frame from jaw # (Teensy #) for # ms"
        );
        assert_eq!(fault_kind("tilt 12.5 deg"), "tilt # deg");
    }

    #[test]
    fn rss_is_read() {
        assert!(rss_kb().is_some_and(|k| k > 0));
    }
}
