//! Data-parallel forward and backward of one batch: the batch's rows split into contiguous
//! ranges, one per worker, each worker with its own activations and gradients. The gradients
//! are summed by the optimizer in worker order, so a run does not depend on scheduling.

use crate::nn::{ResidualMlp, TrainCache};
use crate::rng::Rng;

/// One data-parallel worker: its share of the batch's activations and its own gradients.
pub(crate) struct Worker {
    pub(crate) cache: TrainCache,
    pub(crate) grads: Vec<f32>,
    pub(crate) rng: Rng,
}

impl Worker {
    /// `threads` workers for a model of `params` parameters, worker `i` drawing its dropout
    /// from stream `100 + i` of `root`.
    pub(crate) fn team(threads: usize, params: usize, root: &mut Rng) -> Vec<Worker> {
        (0..threads)
            .map(|i| Worker {
                cache: TrainCache::default(),
                grads: vec![0.0; params],
                rng: root.fork(100 + i as u64),
            })
            .collect()
    }
}

/// Runs `job` for each worker on its range, the first on this thread and the rest on scoped
/// threads; returns when all are done.
pub(crate) fn run_parallel<F>(workers: &mut [Worker], ranges: &[(usize, usize)], job: F)
where
    F: Fn(&mut Worker, (usize, usize)) + Sync,
{
    let (first, rest) = workers.split_first_mut().expect("at least one worker");
    if rest.is_empty() {
        job(first, ranges[0]);
        return;
    }
    std::thread::scope(|scope| {
        for (w, r) in rest.iter_mut().zip(&ranges[1..]) {
            let job = &job;
            scope.spawn(move || job(w, *r));
        }
        job(first, ranges[0]);
    });
}

/// The rows of one batch as the network reads them.
#[derive(Debug, Clone, Copy)]
pub struct BatchInputs<'a> {
    /// Inputs, `rows x spec.inputs`, row-major.
    pub x: &'a [f32],
    /// Embedding row of each batch row.
    pub rows: &'a [usize],
}

/// Forward (with dropout), `loss`, backward over `workers`: `loss` gets the network's outputs
/// (`rows x spec.outputs`) and writes the gradient of the batch loss with respect to them
/// into its second argument; afterwards each worker's `grads` holds its share of the
/// parameter gradient. `out` and `dout` are scratch, kept between steps. Returns what `loss`
/// returned.
pub(crate) fn train_step<T>(
    mlp: &ResidualMlp,
    workers: &mut [Worker],
    batch: BatchInputs<'_>,
    out: &mut Vec<f32>,
    dout: &mut Vec<f32>,
    loss: impl FnOnce(&[f32], &mut [f32]) -> T,
) -> T {
    let rows = batch.rows.len();
    let inputs = mlp.spec().inputs;
    let outputs = mlp.spec().outputs;
    let chunk = rows.div_ceil(workers.len());
    let ranges: Vec<(usize, usize)> = (0..workers.len())
        .map(|i| ((i * chunk).min(rows), ((i + 1) * chunk).min(rows)))
        .collect();
    run_parallel(workers, &ranges, |w, (lo, hi)| {
        if hi > lo {
            mlp.forward_train(
                &mut w.cache,
                &batch.x[lo * inputs..hi * inputs],
                &batch.rows[lo..hi],
                hi - lo,
                true,
                &mut w.rng,
            );
        }
    });
    out.clear();
    for (w, (lo, hi)) in workers.iter().zip(&ranges) {
        if hi > lo {
            out.extend_from_slice(w.cache.outputs(mlp.spec()));
        }
    }
    dout.resize(rows * outputs, 0.0);
    let result = loss(out, dout);
    let dout = &*dout;
    run_parallel(workers, &ranges, |w, (lo, hi)| {
        w.grads.fill(0.0);
        if hi > lo {
            mlp.backward(
                &mut w.grads,
                &mut w.cache,
                &dout[lo * outputs..hi * outputs],
                &batch.rows[lo..hi],
            );
        }
    });
    result
}
