//! `robocap bench-loop`: the full control loop on the virtual rig against a bare
//! cyclictest-style thread in the same run.

use anyhow::{Context, Result};
use clap::Args;
use robocap::live::session::{run_pour, LoopHistograms, PourJob};
use robocap::nn::WeightsDtype;
use robocap::plot::{save_grid_png, Histogram, LinePlot, Series, SeriesStyle};
use robocap::pwp::{PwpModel, PwpPredictor};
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
running the PWP on every tick while the wrist tilts slowly forward: 1 deg/s, or slower for a
run longer than the tilt range allows (at most 90% of max_angle_deg is reached at the end), so
the pour never ends before --seconds however long that is, and the stop weight is never
reached. In the same run, a bare cyclictest-style thread with the same period and priority,
doing nothing but clock_nanosleep(TIMER_ABSTIME), runs on another core as the baseline: what
this machine's scheduler gives any periodic thread.

It prints both wake-up lateness histograms, the ratio of the loop's lateness to the baseline's
at p99 and p99.9 (goal: the loop adds under 10% at p99.9), the tick's compute time, and the
sample-to-command latency (from draining the newest sample to the command being in the arm's
ring; goal: p99.9 under 150 us), plus each sample's age when drained and the arm thread's
command-to-wire time. --load adds a busy thread on the baseline's core (the rig's and the I/O
threads share that core: the control core is kept for the control thread).

Latency on a shared machine is noisy: compare the loop with the baseline of the same run, not
with another run's numbers. --weights f16 (or bf16) converts the model's weights and runs the
16-bit kernel. After the loop, the PWP forward alone is timed on the control core (2,000
calls) and, when target/peers/peers.json exists (`cargo bench --bench peers`), the peers'
forwards of that run are shown beside it. The process's resident memory (RSS) is sampled every
second and reported before the pour, 5 s in, at its peak and at the end: a long run doubles as a
soak of the loop. The real-time grants of the control thread, the I/O threads and the baseline
are printed.

Writes <out>/bench-loop.json, <out>/bench-loop.png (all histograms, log-2 buckets) and one
<out>/hist-<name>.png per histogram (linear bins up to 1.5 x its p99.9, markers at p50, p99,
p99.9).

Examples:
  robocap bench-loop --seconds 60
  robocap bench-loop --seconds 60 --weights f16 --out target/bench-loop-f16
  robocap bench-loop --seconds 1500 --out target/soak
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
    /// The PWP the loop runs (default: the virtual rig's, models/sim/pwp.safetensors).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Run the PWP with its weights converted to f16 or bf16 (the 16-bit kernel); f32: as
    /// the card says.
    #[arg(long, default_value = "f32")]
    pub weights: WeightsDtype,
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
    if let Some(m) = &args.model {
        setup.model = m.clone();
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let model = PwpModel::load(&setup.model)
        .with_context(|| format!("loading the PWP {}", setup.model.display()))?;
    if !args.weights.is_f32() {
        // The loop loads its model from a file, as a lab's does: convert into the output
        // folder and point the setup at it.
        let converted = args
            .out
            .join(format!("pwp-{}.safetensors", args.weights.name()));
        model
            .converted(args.weights)
            .save(&converted)
            .with_context(|| format!("writing {}", converted.display()))?;
        setup.model = converted;
    }
    let model_sha256 = sha256_hex(&setup.model)?;
    setup.realtime.rt = RtRequest {
        core,
        priority,
        lock_memory: true,
    };
    setup.realtime.spin_ns = args.spin_us * 1_000;
    setup.realtime.max_ticks = (args.seconds * 1e9 / TICK_NS as f64).round() as u64;
    // 1 deg/s, slower when the run is longer than the tilt range allows at that speed.
    setup.control.forward_deg_s = (0.9 * setup.control.max_angle_deg / args.seconds).min(1.0);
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
    println!(
        "model {} (sha256 {}), weights {}; wrist {:.3} deg/s",
        setup.model.display(),
        &model_sha256[..16],
        args.weights.name(),
        setup.control.forward_deg_s
    );
    let interrupt = Arc::new(AtomicBool::new(false));
    let rss_stop = Arc::new(AtomicBool::new(false));
    let rss = spawn_rss_sampler(rss_stop.clone());
    let steal_before = steal_ms();
    let report = run_pour(&setup, &job, interrupt, None);
    let steal_after = steal_ms();
    rss_stop.store(true, Ordering::Relaxed);
    let rss = rss.join().unwrap_or_default();
    stop.store(true, Ordering::Relaxed);
    let baseline = baseline
        .join()
        .map_err(|_| anyhow::anyhow!("baseline thread panicked"))?;
    if let Some(l) = load {
        let _ = l.join();
    }
    rig.stop().context("stopping the virtual rig")?;
    let report = report?;

    // The forward alone on the control core, with the loop's model and weights.
    let forward = forward_alone(&setup.model, core, priority)?;
    let peers = read_peers(&project.join("target/peers/peers.json"));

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
            ("PWP forward alone", &forward.1),
        ],
    )?;
    println!("{table}");
    println!(
        "PWP forward alone: {} on the control core, 2,000 calls after the loop",
        forward.0
    );
    match &peers {
        Some(p) => {
            println!("peers (target/peers/peers.json, its own run on a model of the same shape):");
            for (name, us, ratio) in &p.rows {
                println!("  {name:<36} median {us:>7.1} us  {ratio:>5.2}x robocap f32");
            }
        }
        None => println!(
            "peers: target/peers/peers.json not found (bash benches/peers/setup.sh && cargo bench --bench peers)"
        ),
    }
    let (rss_start, rss_end) = (rss_at(&rss, RSS_SETTLED_S), rss.last().map(|r| r.1));
    let rss_peak = rss.iter().map(|r| r.1).max();
    match (rss_start, rss_peak, rss_end) {
        (Some(a), Some(peak), Some(b)) => println!(
            "resident memory (sampled every second): {:.1} MiB before the pour, {:.1} MiB \
             {RSS_SETTLED_S} s in (devices up, memory locked), peak {:.1} MiB ({:+} KiB over \
             the settled figure), {:.1} MiB at the end (devices stopped)",
            rss.first().map_or(0.0, |r| r.1 as f64 / 1024.0),
            a as f64 / 1024.0,
            peak as f64 / 1024.0,
            peak as i64 - a as i64,
            b as f64 / 1024.0,
        ),
        _ => println!("resident memory: /proc/self/status not readable"),
    }
    println!(
        "loop: {} ticks, {} overruns, {} periods skipped; baseline: {} ticks, {} overruns",
        lat.ticks, lat.overruns, lat.skipped_periods, baseline.ticks, baseline.overruns
    );
    println!(
        "lateness ratio loop/baseline: p99 {r99:.2}, p99.9 {r999:.2}  (goal: p99.9 under 1.10)"
    );
    println!(
        "sample-to-command p99.9: {:.1} us  (goal: under 150 us)",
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
    for g in &report.io_realtime {
        println!("{} thread:", g.thread);
        for line in g.grant.to_string().lines() {
            println!("  {line}");
        }
    }
    println!("baseline thread:");
    for line in baseline.grant.to_string().lines() {
        println!("  {line}");
    }

    let json_path = args.out.join("bench-loop.json");
    let doc = json!({
        "seconds": args.seconds,
        "model": setup.model.display().to_string(),
        "model_sha256": model_sha256,
        "weights": args.weights.name(),
        "wrist_deg_s": setup.control.forward_deg_s,
        "forward_alone": {"path": forward.0, "latency": forward.1},
        "peers": peers.as_ref().map(|p| &p.doc),
        "rss_kib_start": rss_start,
        "rss_kib_end": rss_end,
        "rss_kib_peak": rss_peak,
        "rss_kib_every_s": rss.iter().map(|r| r.1).collect::<Vec<u64>>(),
        "io_grants": report.io_realtime,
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
    let each = [
        (
            "baseline-lateness",
            "baseline thread: wake-up lateness",
            &baseline.lateness,
        ),
        (
            "loop-lateness",
            "control loop: wake-up lateness",
            &h.lateness,
        ),
        ("tick-compute", "control loop: tick compute", &h.compute),
        (
            "sample-to-command",
            "control loop: sample-to-command",
            &h.sample_to_command,
        ),
        ("sample-age", "sample age when drained", &h.sample_age),
        (
            "command-to-wire",
            "arm thread: command-to-wire",
            &h.command_to_wire,
        ),
    ];
    for (file, title, hist) in each {
        let path = args.out.join(format!("hist-{file}.png"));
        histogram_png(hist, title, &path)?;
    }
    println!(
        "report {}\nplot   {} and {}/hist-*.png",
        json_path.display(),
        png.display(),
        args.out.display()
    );
    Ok(())
}

/// SHA-256 of a file, hex.
fn sha256_hex(path: &Path) -> Result<String> {
    use sha2::{Digest, Sha256};
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

/// Seconds into the run at which the resident memory counts as the start of the soak: the
/// devices are up and `mlockall` has faulted in what the loop maps.
const RSS_SETTLED_S: f64 = 5.0;

/// Samples the resident memory every second until `stop`: `(seconds since start, KiB)`.
fn spawn_rss_sampler(stop: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<(f64, u64)>> {
    std::thread::spawn(move || {
        let t0 = std::time::Instant::now();
        let mut samples = Vec::new();
        loop {
            if let Some(kib) = rss_kib() {
                samples.push((t0.elapsed().as_secs_f64(), kib));
            }
            if stop.load(Ordering::Relaxed) {
                return samples;
            }
            // Short naps, so the last sample is taken soon after the loop ends.
            for _ in 0..10 {
                std::thread::sleep(std::time::Duration::from_millis(100));
                if stop.load(Ordering::Relaxed) {
                    break;
                }
            }
        }
    })
}

/// The first sample at or after `t_s` (the last one for a shorter run).
fn rss_at(samples: &[(f64, u64)], t_s: f64) -> Option<u64> {
    samples
        .iter()
        .find(|(t, _)| *t >= t_s)
        .or(samples.last())
        .map(|r| r.1)
}

/// Resident memory of this process, KiB (`VmRSS` of /proc/self/status).
fn rss_kib() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

/// Times 2,000 batch-1 predicts of `model` on a thread of its own set up as the control
/// thread was (pinned to `core`, `SCHED_FIFO` `priority` where granted, denormals flushed),
/// back to back: which weights path ran, and the latencies.
fn forward_alone(
    model: &Path,
    core: Option<usize>,
    priority: Option<i32>,
) -> Result<(String, robocap_rt::Percentiles)> {
    let model = PwpModel::load(model).context("loading the PWP for the forward alone")?;
    let request = RtRequest {
        core,
        priority,
        lock_memory: false,
    };
    let thread = std::thread::spawn(move || {
        // A refusal is reported with the control thread's grant; time the forward anyway.
        let _ = robocap_rt::apply(&request);
        robocap_rt::flush_denormals();
        let mut pred = PwpPredictor::new(model, 1);
        let rest = [700.0f32; robocap::dataset::ELECTRODES];
        pred.set_rest_level(&rest);
        let window: Vec<f32> = (0..pred.window_len())
            .map(|i| 690.0 + (i % 23) as f32)
            .collect();
        let mut hist = LatencyHistogram::new();
        for k in 0..2_200u32 {
            let t0 = robocap_rt::now_ns();
            std::hint::black_box(pred.predict(std::hint::black_box(&window), 0));
            if k >= 200 {
                hist.record(robocap_rt::now_ns() - t0);
            }
        }
        (pred.weights_path(), hist.percentiles())
    });
    thread
        .join()
        .map_err(|_| anyhow::anyhow!("the forward timing thread panicked"))
}

/// The peers' figures of the last `cargo bench --bench peers`.
struct Peers {
    /// `(name, median us, ratio to robocap f32)` per runtime.
    rows: Vec<(String, f64, f64)>,
    /// The file's content.
    doc: serde_json::Value,
}

fn read_peers(path: &Path) -> Option<Peers> {
    let doc: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()?;
    let rows = doc["rows"]
        .as_array()?
        .iter()
        .filter_map(|r| {
            Some((
                r["name"].as_str()?.to_string(),
                r["median_us"].as_f64()?,
                r["ratio_to_robocap_f32"].as_f64()?,
            ))
        })
        .collect();
    Some(Peers { rows, doc })
}

/// One histogram as a PNG: 60 linear bins from 0 to 1.5 x its p99.9 (what lies beyond is
/// counted in the title), markers at p50, p99 and p99.9.
fn histogram_png(h: &LatencyHistogram, title: &str, path: &Path) -> Result<()> {
    const BINS: usize = 60;
    let p = h.percentiles();
    let top_us = (p.p999_us * 1.5).max(1.0);
    let width = top_us / BINS as f64;
    let mut counts = vec![0u64; BINS];
    let mut beyond = 0u64;
    for v in h.histogram().iter_recorded() {
        let us = v.value_iterated_to() as f64 * 1e-3;
        let n = v.count_at_value();
        if us >= top_us {
            beyond += n;
        } else {
            counts[((us / width) as usize).min(BINS - 1)] += n;
        }
    }
    let bins = counts
        .into_iter()
        .enumerate()
        .map(|(i, c)| (i as f64 * width, (i + 1) as f64 * width, c))
        .collect();
    let title = format!(
        "{title}: {} values, {beyond} above {top_us:.0} us, max {:.0} us",
        p.count, p.max_us
    );
    Histogram::new(title, "us", bins)
        .marker(p.p50_us, "p50")
        .marker(p.p99_us, "p99")
        .marker(p.p999_us, "p99.9")
        .save_png(path)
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
