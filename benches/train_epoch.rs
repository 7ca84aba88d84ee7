//! Seconds per PWP training epoch on the 40 real pours (about 80,000 windows), against a
//! baseline measured in the same run: faer multiplying matrices of the same shapes as one
//! training step's forward and backward passes, as many steps as the epoch has. The ratio says
//! how much of the epoch is spent outside dense matmuls (loss, batching, dropout, Adam, threads).
//!
//! `cargo bench --bench train_epoch` (data from ROBOCAP_REAL_DATA or ../shared/data/robocap-pours-2023).

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use robocap::dataset::Dataset;
use robocap::train::pwp::{train_pwp, PwpTrainConfig, PwpTrainJob};
use std::path::PathBuf;
use std::time::Instant;

fn data_dir() -> PathBuf {
    std::env::var_os("ROBOCAP_REAL_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/robocap-pours-2023")
        })
}

/// The dense matmuls of one step of `rows` rows, each on one of `threads` threads' share:
/// forward W X per layer, backward dW += dY X^T and dX = W^T dY per layer.
/// One thread's weights and inputs, layer by layer.
type LayerBufs = (Vec<Mat<f32>>, Vec<Mat<f32>>);

fn gemm_step(rows: usize, threads: usize, bufs: &mut [LayerBufs]) {
    let share = rows.div_ceil(threads);
    std::thread::scope(|s| {
        for (ws, xs) in bufs.iter_mut() {
            s.spawn(move || {
                for (w, x) in ws.iter().zip(xs.iter_mut()) {
                    let (o, i) = (w.nrows(), w.ncols());
                    let mut y = Mat::<f32>::zeros(o, share);
                    matmul(
                        y.as_mut(),
                        Accum::Replace,
                        w.as_ref(),
                        x.as_ref(),
                        1.0,
                        Par::Seq,
                    );
                    let mut dw = Mat::<f32>::zeros(o, i);
                    matmul(
                        dw.as_mut(),
                        Accum::Add,
                        y.as_ref(),
                        x.as_ref().transpose(),
                        1.0,
                        Par::Seq,
                    );
                    matmul(
                        x.as_mut(),
                        Accum::Replace,
                        w.as_ref().transpose(),
                        y.as_ref(),
                        1.0,
                        Par::Seq,
                    );
                }
            });
        }
    });
}

fn main() {
    let dir = data_dir();
    let dataset = Dataset::load(&dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display()));
    let windows: usize = dataset.trials.iter().map(|t| t.len() - 9).sum();
    let config = PwpTrainConfig {
        epochs: 2,
        val_fraction: 0.0,
        ..PwpTrainConfig::default()
    };
    let threads = config.threads;
    let started = Instant::now();
    let outcome = train_pwp(PwpTrainJob {
        dataset: &dataset,
        dataset_label: dir.display().to_string(),
        substance: None,
        exclude: Vec::new(),
        init: None,
        config: config.clone(),
        log_path: None,
        progress: false,
    })
    .expect("training runs");
    let total = started.elapsed().as_secs_f64();
    let per_epoch: Vec<f64> = outcome.epochs.iter().map(|e| e.train_seconds).collect();

    // Baseline: the same matmul shapes, as many steps as one epoch, 128 + ~2 x 100 rows each.
    let steps = windows.div_ceil(config.batch_size);
    let rows = config.batch_size + config.aux_prefixes * 100;
    let share = rows.div_ceil(threads);
    let layer_shapes: Vec<(usize, usize)> = std::iter::once((256, 150))
        .chain(std::iter::repeat_n((256, 256), 7))
        .chain([(3, 256)])
        .collect();
    let mut bufs: Vec<LayerBufs> = (0..threads)
        .map(|_| {
            let ws = layer_shapes
                .iter()
                .map(|&(o, i)| Mat::from_fn(o, i, |r, c| ((r * 7 + c) % 13) as f32 * 1e-3))
                .collect();
            let xs = layer_shapes
                .iter()
                .map(|&(_, i)| Mat::from_fn(i, share, |r, c| ((r + c) % 5) as f32 * 1e-2))
                .collect();
            (ws, xs)
        })
        .collect();
    let t = Instant::now();
    for _ in 0..steps {
        gemm_step(rows, threads, &mut bufs);
    }
    let gemm = t.elapsed().as_secs_f64();

    let best = per_epoch.iter().cloned().fold(f64::INFINITY, f64::min);
    println!(
        "PWP training on {} trials, {windows} windows per epoch, {threads} threads",
        dataset.trials.len()
    );
    for (i, s) in per_epoch.iter().enumerate() {
        println!("  epoch {}: {s:.2} s", i + 1);
    }
    println!("  whole run incl. setup: {total:.2} s");
    println!(
        "baseline (faer matmuls of one epoch's shapes, {steps} steps x {rows} rows): {gemm:.2} s"
    );
    println!(
        "epoch / matmul baseline: {:.2} (best epoch {best:.2} s; goal <= 5 s)",
        best / gemm
    );
}
