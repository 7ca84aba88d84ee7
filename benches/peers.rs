//! The PWP's batch-1 forward against its peers, in one run on one core.
//!
//! What a user would pick instead of a hand-written forward is a runtime: ONNX Runtime (one
//! intra-op thread) or PyTorch eager. This bench runs all of them on the same inputs, in the
//! same process tree, pinned to the same core, and reports each as a ratio to robocap's f32
//! forward of the same run:
//!
//! - robocap f32 (faer), f16 and bf16 (the hand-written 16-bit kernel, `crate::nn::half`),
//!   each `PwpPredictor::forward_encoded`: the MLP from the encoded input vector and the
//!   substance row to the three outputs;
//! - ONNX Runtime and PyTorch eager on the same encoded vectors (benches/peers/pwp_peers.py,
//!   started from here so it inherits the pinning), the model exported to ONNX by hand from
//!   the same safetensors file and card;
//! - the floors: one pass over the f32 weights a forward reads, and over the 16-bit ones.
//!
//! The inputs are real windows: 512 windows spread over the 40 real pours of
//! `ROBOCAP_REAL_DATA` (default ../shared/data/robocap-pours-2023), encoded by robocap as the control loop encodes them
//! (rest-referenced counts, wrist angle, history block means: `InputEncoder`), so every runtime
//! times only the network. The peers' outputs are checked against robocap's f32 outputs on all
//! 512 (max |difference|, bound 1e-3 in the network's units: grams per window and samples), and
//! the 16-bit forwards are compared with f32 too.
//!
//! robocap's forwards are timed before and after the Python peers; the ratios use the mean of
//! the two medians. Writes target/peers/peers.json (docs/benchmarks/peers.json is a copy).
//!
//! ```text
//! bash benches/peers/setup.sh      # once: target/bench-pyenv with onnx, onnxruntime, torch
//! cargo bench --bench peers
//! ```
//! Environment: `ROBOCAP_PEERS_MODEL` (default models/pwp.safetensors), `ROBOCAP_PEERS_CORE`
//! (default the last core), `ROBOCAP_BENCH_PYTHON` (default target/bench-pyenv/bin/python),
//! `ROBOCAP_PEERS_CALLS` (timed calls per runtime, default 20000). Without the venv the Python
//! peers are skipped with the reason printed; robocap's figures are still measured.

use std::hint::black_box;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use robocap::dataset::wrist::{TiltProfile, WristAngle};
use robocap::dataset::{Dataset, ELECTRODES};
use robocap::nn::WeightsDtype;
use robocap::pwp::context::recorded_context;
use robocap::pwp::{rest_level, PwpModel, PwpPredictor, WindowContext};
use serde_json::{json, Value};
use sha2::{Digest, Sha256};

/// Encoded inputs the runtimes cycle through.
const INPUTS: usize = 512;
/// Largest |peer - robocap f32| accepted as "the same network", in output units.
const SAME_BOUND: f64 = 1e-3;

fn project() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn env_or(name: &str, default: impl Into<String>) -> String {
    std::env::var(name).unwrap_or_else(|_| default.into())
}

/// Per-call times of `calls` calls of `f(k)`, after `warm` untimed calls, in microseconds.
fn time_calls(calls: usize, warm: usize, mut f: impl FnMut(usize)) -> Vec<f64> {
    for k in 0..warm {
        f(k);
    }
    let mut us = Vec::with_capacity(calls);
    for k in 0..calls {
        let t0 = Instant::now();
        f(k);
        us.push(t0.elapsed().as_nanos() as f64 * 1e-3);
    }
    us
}

fn stats(mut us: Vec<f64>) -> Value {
    us.sort_by(f64::total_cmp);
    let at = |q: f64| us[((us.len() - 1) as f64 * q).round() as usize];
    json!({
        "calls": us.len(),
        "median_us": at(0.5),
        "p99_us": at(0.99),
        "mean_us": us.iter().sum::<f64>() / us.len() as f64,
        "min_us": us[0],
    })
}

fn median(v: &Value) -> f64 {
    v["median_us"].as_f64().unwrap_or(f64::NAN)
}

/// `INPUTS` encoded inputs (and their substance rows) spread evenly over every
/// non-overlapping window of the real pours, encoded as the control loop encodes them.
fn real_inputs(pred: &mut PwpPredictor, dataset: &Path) -> anyhow::Result<(Vec<f32>, Vec<usize>)> {
    let data = Dataset::load(dataset)?;
    let card = pred.model().card.clone();
    let window = card.window_samples;
    let len = window * ELECTRODES;
    let width = pred.input_width();
    let mut all: Vec<(usize, usize)> = Vec::new();
    for (t, trial) in data.trials.iter().enumerate() {
        let n = trial.capacitance.counts.len();
        all.extend((0..n.saturating_sub(window) / window).map(|w| (t, w * window)));
    }
    anyhow::ensure!(!all.is_empty(), "{}: no windows", dataset.display());
    let mut xs = vec![0.0f32; INPUTS * width];
    let mut rows = Vec::with_capacity(INPUTS);
    for (k, dst) in xs.chunks_exact_mut(width).enumerate() {
        let (t, start) = all[k * all.len() / INPUTS];
        let trial = &data.trials[t];
        let flat: &[f32] = trial.capacitance.counts.as_flattened();
        let rest = rest_level(&flat[..len]);
        pred.set_rest_level(&rest);
        let wrist = WristAngle::of(trial, TiltProfile::default());
        let mut ctx = WindowContext::at_rest(&rest);
        let wrist_deg = wrist.deg(trial.capacitance.t_s[start + window - 1]) as f32;
        recorded_context(&card.kind.context, flat, start, wrist_deg, &rest, &mut ctx);
        pred.encode(
            &flat[start * ELECTRODES..start * ELECTRODES + len],
            &ctx,
            dst,
        );
        rows.push(
            card.substance_row(&trial.meta.substance)
                .ok_or_else(|| anyhow::anyhow!("{}: substance not in the card", trial.id))?,
        );
    }
    Ok((xs, rows))
}

/// Sum of every value, 32 independent lanes: memory speed, not add latency.
fn stream_f32(values: &[f32]) -> f32 {
    let mut acc = [0.0f32; 32];
    for c in values.chunks_exact(32) {
        for (a, v) in acc.iter_mut().zip(c) {
            *a += *v;
        }
    }
    acc.iter().sum()
}

/// The same over integers: the 16-bit weights' bytes packed two values to a `u32` (their
/// count of bytes is what is measured, read as wide as the f32 floor reads its own).
fn stream_u32(values: &[u32]) -> u32 {
    let mut acc = [0u32; 32];
    for c in values.chunks_exact(32) {
        for (a, v) in acc.iter_mut().zip(c) {
            *a = a.wrapping_add(*v);
        }
    }
    acc.iter().fold(0u32, |s, v| s.wrapping_add(*v))
}

/// Outputs of every input, and the per-call times, of one predictor.
fn run_robocap(
    pred: &mut PwpPredictor,
    xs: &[f32],
    rows: &[usize],
    calls: usize,
) -> (Vec<[f32; 3]>, Value) {
    let width = pred.input_width();
    let outs: Vec<[f32; 3]> = xs
        .chunks_exact(width)
        .zip(rows)
        .map(|(x, r)| pred.forward_encoded(x, *r))
        .collect();
    let times = time_calls(calls, INPUTS, |k| {
        let i = k % INPUTS;
        black_box(pred.forward_encoded(black_box(&xs[i * width..(i + 1) * width]), rows[i]));
    });
    (outs, stats(times))
}

fn max_abs_diff(a: &[[f32; 3]], b: &[[f64; 3]]) -> f64 {
    a.iter()
        .zip(b)
        .flat_map(|(a, b)| (0..3).map(move |j| (a[j] as f64 - b[j]).abs()))
        .fold(0.0, f64::max)
}

fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg").map_or_else(|_| "n/a".into(), |s| s.trim().into())
}

fn main() -> anyhow::Result<()> {
    // `cargo bench` passes `--bench`; nothing to parse.
    let root = project();
    let model_path = PathBuf::from(env_or(
        "ROBOCAP_PEERS_MODEL",
        root.join("models/pwp.safetensors").display().to_string(),
    ));
    let dataset = std::env::var_os("ROBOCAP_REAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| root.join("../shared/data/robocap-pours-2023"));
    let calls: usize = env_or("ROBOCAP_PEERS_CALLS", "20000").parse()?;
    let cores = core_affinity::get_core_ids().unwrap_or_default();
    let core = std::env::var("ROBOCAP_PEERS_CORE")
        .ok()
        .and_then(|c| c.parse().ok())
        .or(cores.last().map(|c| c.id));
    let pinned =
        core.is_some_and(|id| core_affinity::set_for_current(core_affinity::CoreId { id }));
    robocap_rt::flush_denormals();
    let load_start = loadavg();

    let bytes = std::fs::read(&model_path)?;
    let sha = format!("{:x}", Sha256::digest(&bytes));
    let model = PwpModel::load(&model_path)?;
    anyhow::ensure!(
        model.card.kind.weights_dtype.is_f32(),
        "{}: the peers compare with an f32 model; give the f32 one",
        model_path.display()
    );
    let mut f32p = PwpPredictor::new(model.clone(), 1);
    let mut f16p = PwpPredictor::new(model.converted(WeightsDtype::F16), 1);
    let mut bf16p = PwpPredictor::new(model.converted(WeightsDtype::Bf16), 1);
    println!(
        "peers: {} (sha256 {}), {} parameters; core {} ({}); load {}",
        model_path.display(),
        &sha[..16],
        model.mlp.params().len(),
        core.map_or("any".into(), |c| c.to_string()),
        if pinned { "pinned" } else { "not pinned" },
        load_start
    );
    let (xs, rows, inputs_from) = match real_inputs(&mut f32p, &dataset) {
        Ok((x, r)) => (
            x,
            r,
            format!(
                "{INPUTS} windows of the real pours in {}",
                dataset.display()
            ),
        ),
        Err(e) => {
            println!("no real pours ({e:#}): synthetic inputs (standard normal)");
            let mut rng = robocap::rng::Rng::seed_from_u64(1);
            let x = (0..INPUTS * f32p.input_width())
                .map(|_| rng.normal() as f32)
                .collect();
            let n = model.card.substances.len();
            (
                x,
                (0..INPUTS).map(|i| i % n).collect(),
                "synthetic standard-normal inputs".into(),
            )
        }
    };
    let width = f32p.input_width();

    // Round 1 of robocap's forwards and the floors.
    let f16_bits: Vec<u16> = {
        let m = robocap::nn::HalfMlp::from_mlp(&model.mlp, robocap::nn::half::Half::F16);
        m.matrices().flat_map(|w| w.bits().to_vec()).collect()
    };
    let f16_words: Vec<u32> = f16_bits
        .chunks(2)
        .map(|p| u32::from(p[0]) | u32::from(*p.get(1).unwrap_or(&0)) << 16)
        .collect();
    let params = model.mlp.params().to_vec();
    let floors = |label: &str| {
        let f32_floor = stats(time_calls(calls / 4, 50, |_| {
            black_box(stream_f32(black_box(&params)));
        }));
        let f16_floor = stats(time_calls(calls / 4, 50, |_| {
            black_box(stream_u32(black_box(&f16_words)));
        }));
        println!(
            "{label}: floors f32 {:.1} us, 16-bit {:.1} us",
            median(&f32_floor),
            median(&f16_floor)
        );
        (f32_floor, f16_floor)
    };
    let (out_f32, f32_a) = run_robocap(&mut f32p, &xs, &rows, calls);
    let (out_f16, f16_a) = run_robocap(&mut f16p, &xs, &rows, calls);
    let (out_bf16, bf16_a) = run_robocap(&mut bf16p, &xs, &rows, calls);
    let (floor32_a, floor16_a) = floors("round 1");
    println!(
        "round 1: robocap f32 {:.1} us, f16 {:.1} us ({}), bf16 {:.1} us",
        median(&f32_a),
        median(&f16_a),
        f16p.weights_path(),
        median(&bf16_a)
    );

    // The Python peers, on the same core (a child inherits this thread's affinity).
    let out_dir = root.join("target/peers");
    std::fs::create_dir_all(&out_dir)?;
    let bin = out_dir.join("inputs.f32");
    std::fs::write(
        &bin,
        xs.iter().flat_map(|v| v.to_le_bytes()).collect::<Vec<u8>>(),
    )?;
    let manifest = out_dir.join("inputs.json");
    std::fs::write(
        &manifest,
        serde_json::to_string(
            &json!({"width": width, "count": INPUTS, "rows": rows, "inputs": bin}),
        )?,
    )?;
    let python = PathBuf::from(env_or(
        "ROBOCAP_BENCH_PYTHON",
        root.join("target/bench-pyenv/bin/python")
            .display()
            .to_string(),
    ));
    let py_out = out_dir.join("python.json");
    let peers: Value = if python.exists() {
        let status = Command::new(&python)
            .arg(root.join("benches/peers/pwp_peers.py"))
            .args(["--model".as_ref(), model_path.as_os_str()])
            .args(["--inputs".as_ref(), manifest.as_os_str()])
            .args(["--out".as_ref(), py_out.as_os_str()])
            .args(["--calls", &calls.to_string()])
            .env("OMP_NUM_THREADS", "1")
            .status()?;
        anyhow::ensure!(status.success(), "{} failed: {status}", python.display());
        serde_json::from_str(&std::fs::read_to_string(&py_out)?)?
    } else {
        let why = format!(
            "{} not found: run `bash benches/peers/setup.sh` for ONNX Runtime and PyTorch",
            python.display()
        );
        println!("skipping the Python peers: {why}");
        json!({"onnxruntime": {"skipped": why}, "pytorch": {"skipped": why}})
    };

    // Round 2 of robocap's forwards, after the peers.
    let (_, f32_b) = run_robocap(&mut f32p, &xs, &rows, calls);
    let (_, f16_b) = run_robocap(&mut f16p, &xs, &rows, calls);
    let (_, bf16_b) = run_robocap(&mut bf16p, &xs, &rows, calls);
    let (floor32_b, floor16_b) = floors("round 2");
    let mean2 = |a: &Value, b: &Value| (median(a) + median(b)) / 2.0;
    let f32_us = mean2(&f32_a, &f32_b);
    let f16_us = mean2(&f16_a, &f16_b);
    let bf16_us = mean2(&bf16_a, &bf16_b);
    let floor32 = mean2(&floor32_a, &floor32_b);
    let floor16 = mean2(&floor16_a, &floor16_b);

    let widen = |o: &[[f32; 3]]| {
        o.iter()
            .map(|v| v.map(f64::from))
            .collect::<Vec<[f64; 3]>>()
    };
    let f16_diff = max_abs_diff(&out_f16, &widen(&out_f32));
    let bf16_diff = max_abs_diff(&out_bf16, &widen(&out_f32));
    let mut table = vec![
        (
            "robocap f32 (faer)".to_string(),
            f32_us,
            json!({"round_1": f32_a, "round_2": f32_b}),
        ),
        (
            format!("robocap {}", f16p.weights_path()),
            f16_us,
            json!({"round_1": f16_a, "round_2": f16_b, "max_abs_diff_vs_f32": f16_diff}),
        ),
        (
            format!("robocap {}", bf16p.weights_path()),
            bf16_us,
            json!({"round_1": bf16_a, "round_2": bf16_b, "max_abs_diff_vs_f32": bf16_diff}),
        ),
    ];
    let mut doc_peers = serde_json::Map::new();
    for name in ["onnxruntime", "pytorch"] {
        let mut p = peers[name].clone();
        if p.get("skipped").is_some() {
            println!("{name}: skipped: {}", p["skipped"]);
            doc_peers.insert(name.into(), p);
            continue;
        }
        let outs: Vec<[f64; 3]> = serde_json::from_value(p["outputs"].take())?;
        let diff = max_abs_diff(&out_f32, &outs);
        let peer_us = median(&p);
        let obj = p.as_object_mut().expect("object");
        obj.remove("outputs");
        obj.insert("max_abs_diff_vs_robocap_f32".into(), json!(diff));
        obj.insert("same_outputs".into(), json!(diff <= SAME_BOUND));
        obj.insert("ratio_to_robocap_f32".into(), json!(peer_us / f32_us));
        anyhow::ensure!(
            diff <= SAME_BOUND,
            "{name} computes another network: max |diff| {diff} > {SAME_BOUND}"
        );
        table.push((
            format!("{name} {}", p["version"].as_str().unwrap_or("")),
            median(&p),
            json!(null),
        ));
        doc_peers.insert(name.into(), p);
    }
    table.push((
        "floor: f32 weights, one pass".into(),
        floor32,
        json!({"round_1": floor32_a, "round_2": floor32_b, "bytes": params.len() * 4}),
    ));
    table.push((
        "floor: 16-bit weights, one pass".into(),
        floor16,
        json!({"round_1": floor16_a, "round_2": floor16_b, "bytes": f16_bits.len() * 2}),
    ));

    println!(
        "\n{:<44} {:>10} {:>14}",
        "batch-1 forward (encoded input -> outputs)", "median us", "x robocap f32"
    );
    for (name, us, _) in &table {
        println!("{name:<44} {us:>10.1} {:>14.2}", us / f32_us);
    }
    println!(
        "f16 vs f32 outputs: max |diff| {f16_diff:.2e}; bf16: {bf16_diff:.2e}; peers checked within {SAME_BOUND:.0e}"
    );
    let load_end = loadavg();
    println!("load average at start: {load_start}; at end: {load_end}");

    let doc = json!({
        "command": "bash benches/peers/setup.sh && cargo bench --bench peers",
        "model": model_path.strip_prefix(&root).unwrap_or(&model_path).display().to_string(),
        "model_sha256": sha,
        "inputs": inputs_from,
        "core": core,
        "pinned": pinned,
        "calls_per_runtime": calls,
        "what_is_timed": "one batch-1 MLP forward from the encoded input vector (window, wrist angle, history) and the substance row to the three outputs, embedding lookup included; input encoding excluded (done once by robocap)",
        "loadavg_start": load_start,
        "loadavg_end": load_end,
        "robocap_f32_median_us": f32_us,
        "robocap_f16_median_us": f16_us,
        "robocap_bf16_median_us": bf16_us,
        "f16_to_f32": f16_us / f32_us,
        "bf16_to_f32": bf16_us / f32_us,
        "floor_f32_us": floor32,
        "floor_16bit_us": floor16,
        "rows": table.iter().map(|(n, us, detail)| json!({"name": n, "median_us": us, "ratio_to_robocap_f32": us / f32_us, "detail": detail})).collect::<Vec<_>>(),
        "peers": doc_peers,
        "python": {"python": peers.get("python"), "numpy": peers.get("numpy")},
    });
    let json_path = out_dir.join("peers.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&doc)? + "\n")?;
    println!("report {}", json_path.display());
    Ok(())
}
