//! `robocap bench-loop`: the full control loop on the virtual rig against a bare
//! cyclictest-style thread in the same run.

use anyhow::{Context, Result};
use clap::Args;
use robocap::live::session::{run_pour, LoopHistograms, PourJob};
use robocap::plot::{save_grid_png, LinePlot, Series, SeriesStyle};
use robocap::rig::virtual_rig_setup;
use robocap::rig::{Rig, RigConfig, WorldSettings};
use robocap_controller::TICK_NS;
use robocap_rt::{spawn_baseline, spawn_busy_load, write_table, LatencyHistogram, RtRequest};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

pub const ABOUT: &str =
    "Measure the control loop's latency on the virtual rig against a bare periodic thread";

pub const LONG_ABOUT: &str = "\
Run the full control loop for --seconds on the virtual rig: both Teensy readers on their
ptys, the scale reader, the arm link over TCP, the recorder, and the pinned control thread
running the PWP on every tick while the wrist tilts slowly forward (1 deg/s, so that nothing
pours and the pour never ends early). In the same run, a bare cyclictest-style thread with the
same period and priority, doing nothing but clock_nanosleep(TIMER_ABSTIME), runs on another
core as the baseline: what this machine's scheduler gives any periodic thread.

It prints both wake-up lateness histograms, the ratio of the loop's lateness to the baseline's
at p99 and p99.9 (goal: the loop adds under 10% at p99.9), the tick's compute time, and the
sample-to-command latency (from draining the newest sample to the command being in the arm's
ring; goal: p99.9 under 200 us), plus each sample's age when drained and the arm thread's
command-to-wire time. --load adds a busy thread on the baseline's core (the rig's and the I/O
threads share that core: the control core is kept for the control thread).

Latency on a shared machine is noisy: compare the loop with the baseline of the same run, not
with another run's numbers. Writes <out>/bench-loop.json and <out>/bench-loop.png.

Examples:
  robocap bench-loop --seconds 60
  robocap bench-loop --seconds 60 --load --out /tmp/bench
  robocap bench-loop --seconds 30 --core 1 --baseline-core 0 --priority 90";

#[derive(Debug, Args)]
pub struct BenchLoopArgs {
    /// How long to run, s.
    #[arg(long, default_value_t = 60.0)]
    pub seconds: f64,
    /// Core of the control thread (default: the last core).
    #[arg(long)]
    pub core: Option<usize>,
    /// Core of the baseline thread (default: the first core).
    #[arg(long)]
    pub baseline_core: Option<usize>,
    /// SCHED_FIFO priority of both threads (0: none).
    #[arg(long, default_value_t = 80)]
    pub priority: i32,
    /// Busy-wait this long before each deadline, us (both threads).
    #[arg(long, default_value_t = 0)]
    pub spin_us: u64,
    /// A busy thread on the baseline's core, for the whole run.
    #[arg(long)]
    pub load: bool,
    /// Niceness of the busy thread: 19 (default) takes every cycle the rig and the I/O threads
    /// leave; 0 competes with them evenly, and can starve the simulated Teensys into a
    /// jaw-silent abort (which is then the controller doing its job).
    #[arg(long, default_value_t = 19, allow_hyphen_values = true)]
    pub load_nice: i32,
    /// Where the report and plot go.
    #[arg(long, default_value = "target/bench-loop")]
    pub out: PathBuf,
}

pub fn run(args: BenchLoopArgs) -> Result<()> {
    anyhow::ensure!(
        args.seconds.is_finite() && args.seconds >= 1.0,
        "--seconds must be at least 1"
    );
    let cores: Vec<usize> = core_affinity::get_core_ids()
        .unwrap_or_default()
        .into_iter()
        .map(|c| c.id)
        .collect();
    let core = args.core.or(cores.last().copied());
    let baseline_core = args.baseline_core.or(cores.first().copied());
    let priority = (args.priority > 0).then_some(args.priority);

    // Every thread started from here on (the rig's, the readers', the arm link's) stays off
    // the control thread's core, as `isolcpus` would keep a lab PC's other work off it.
    if let Some(c) = core {
        robocap_rt::keep_off_core(c);
    }
    let rig = Rig::start(RigConfig {
        world: WorldSettings {
            substance: Some("water".into()),
            ..WorldSettings::default()
        },
        ..RigConfig::default()
    })
    .context("starting the virtual rig")?;
    let project = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let runs = args.out.join("runs");
    let mut setup = virtual_rig_setup(&rig, &project, runs);
    setup.realtime.rt = RtRequest {
        core,
        priority,
        lock_memory: true,
    };
    setup.realtime.spin_ns = args.spin_us * 1_000;
    setup.realtime.max_ticks = (args.seconds * 1e9 / TICK_NS as f64).round() as u64;
    setup.control.forward_deg_s = 1.0;
    setup.control.pour_time_limit_s = args.seconds + 60.0;
    setup.control.settle_s = 0.0;
    let job = PourJob {
        target_g: 1e6,
        substance: "water".into(),
        fill_g: None,
        id: Some(format!(
            "bench-{}",
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs())
        )),
        stop_at_estimate_g: Some(1e6),
    };

    let stop = Arc::new(AtomicBool::new(false));
    let load = if args.load {
        Some(spawn_busy_load(
            baseline_core,
            args.load_nice,
            stop.clone(),
        )?)
    } else {
        None
    };
    let baseline_request = RtRequest {
        core: baseline_core,
        priority,
        lock_memory: false,
    };
    let baseline = spawn_baseline(TICK_NS, baseline_request, stop.clone())?;
    println!(
        "robocap bench-loop: {} s, control on core {}, baseline on core {}{}",
        args.seconds,
        core.map_or("any".into(), |c| c.to_string()),
        baseline_core.map_or("any".into(), |c| c.to_string()),
        if args.load {
            ", busy load on the baseline's core"
        } else {
            ""
        }
    );
    let interrupt = Arc::new(AtomicBool::new(false));
    let steal_before = steal_ms();
    let report = run_pour(&setup, &job, interrupt, None);
    let steal_after = steal_ms();
    stop.store(true, Ordering::Relaxed);
    let baseline = baseline
        .join()
        .map_err(|_| anyhow::anyhow!("baseline thread panicked"))?;
    if let Some(l) = load {
        let _ = l.join();
    }
    rig.stop().context("stopping the virtual rig")?;
    let report = report?;

    let base = baseline.lateness.percentiles();
    let lat = &report.latency;
    let ratio = |a: f64, b: f64| if b > 0.0 { a / b } else { f64::NAN };
    let r99 = ratio(lat.wake_lateness.p99_us, base.p99_us);
    let r999 = ratio(lat.wake_lateness.p999_us, base.p999_us);

    let mut table = String::new();
    write_table(
        &mut table,
        &[
            ("baseline lateness", &base),
            ("loop lateness", &lat.wake_lateness),
            ("tick compute", &lat.compute),
            ("sample-to-command", &lat.sample_to_command),
            ("sample age", &report.sample_age),
            ("command-to-wire", &report.command_to_wire),
        ],
    )?;
    println!("{table}");
    println!(
        "loop: {} ticks, {} overruns, {} periods skipped; baseline: {} ticks, {} overruns",
        lat.ticks, lat.overruns, lat.skipped_periods, baseline.ticks, baseline.overruns
    );
    println!(
        "lateness ratio loop/baseline: p99 {r99:.2}, p99.9 {r999:.2}  (goal: p99.9 under 1.10)"
    );
    println!(
        "sample-to-command p99.9: {:.1} us  (goal: under 200 us)",
        lat.sample_to_command.p999_us
    );
    if let (Some(a), Some(b)) = (&steal_before, &steal_after) {
        let per_cpu: Vec<String> = a
            .iter()
            .zip(b)
            .enumerate()
            .map(|(cpu, (a, b))| format!("cpu{cpu} {} ms", b.saturating_sub(*a)))
            .collect();
        println!(
            "time the hypervisor took from the CPUs during the run (steal): {}",
            per_cpu.join(", ")
        );
    }
    println!("control thread:");
    for line in report.realtime.to_string().lines() {
        println!("  {line}");
    }
    println!("baseline thread:");
    for line in baseline.grant.to_string().lines() {
        println!("  {line}");
    }

    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let json_path = args.out.join("bench-loop.json");
    let doc = json!({
        "seconds": args.seconds,
        "load": args.load,
        "control_core": core,
        "baseline_core": baseline_core,
        "priority": priority,
        "baseline_lateness": base,
        "loop": report.latency,
        "sample_age": report.sample_age,
        "command_to_wire": report.command_to_wire,
        "ratio_p99": r99,
        "ratio_p999": r999,
        "control_grant": report.realtime,
        "baseline_grant": baseline.grant,
        "pour_report": report.report,
        "steal_ms": steal_before.zip(steal_after).map(|(a, b)| {
            a.iter().zip(&b).map(|(a, b)| b.saturating_sub(*a)).collect::<Vec<u64>>()
        }),
    });
    std::fs::write(&json_path, serde_json::to_string_pretty(&doc)?)
        .with_context(|| format!("writing {}", json_path.display()))?;
    let png = args.out.join("bench-loop.png");
    let h = report
        .histograms
        .as_ref()
        .expect("a finished pour carries its histograms");
    latency_plots(&baseline.lateness, h, &png)?;
    println!("report {}\nplot   {}", json_path.display(), png.display());
    Ok(())
}

/// Per-CPU steal time so far (the hypervisor running something else on our vCPU), ms, from
/// `/proc/stat`; `None` where it cannot be read.
fn steal_ms() -> Option<Vec<u64>> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    // USER_HZ is 100 on every Linux ABI robocap runs on: one tick is 10 ms.
    let ms_per_tick = 1000 / 100;
    text.lines()
        .filter(|l| l.starts_with("cpu") && l.as_bytes().get(3).is_some_and(u8::is_ascii_digit))
        .map(|l| {
            l.split_whitespace()
                .nth(8)?
                .parse::<u64>()
                .ok()
                .map(|t| t * ms_per_tick)
        })
        .collect()
}

/// Log-2 buckets of a histogram as plot points (bucket upper bound in us, ticks).
fn bucket_points(h: &LatencyHistogram) -> Vec<(f64, f64)> {
    h.buckets()
        .into_iter()
        .filter(|&(_, n)| n > 0)
        .map(|(upper, n)| (upper as f64 * 1e-3, n as f64))
        .collect()
}

/// Lateness of the loop against the baseline's; compute and sample-to-command below.
fn latency_plots(baseline: &LatencyHistogram, h: &LoopHistograms, path: &Path) -> Result<()> {
    let lateness = LinePlot::new(
        "wake-up lateness (log-2 buckets)",
        "lateness, us (bucket upper bound)",
        "ticks",
    )
    .series(Series::new(
        "baseline thread",
        bucket_points(baseline),
        SeriesStyle::Line,
    ))
    .series(Series::new(
        "control loop",
        bucket_points(&h.lateness),
        SeriesStyle::Line,
    ))
    .log_y(true);
    let work = LinePlot::new(
        "the loop's own latencies (log-2 buckets)",
        "us (bucket upper bound)",
        "ticks",
    )
    .series(Series::new(
        "tick compute",
        bucket_points(&h.compute),
        SeriesStyle::Line,
    ))
    .series(Series::new(
        "sample-to-command",
        bucket_points(&h.sample_to_command),
        SeriesStyle::Line,
    ))
    .series(Series::new(
        "command-to-wire",
        bucket_points(&h.command_to_wire),
        SeriesStyle::Line,
    ))
    .log_y(true);
    save_grid_png(path, &[lateness, work], 1, (1000, 900))
}
