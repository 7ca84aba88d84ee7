//! Either network under training: one full-batch step (forward, loss, backward, Adam) and the
//! scoring of a set of closings without dropout.

use super::PassScores;
use crate::classify::slurp::SlurpActivations;
use crate::classify::{ClassList, ClassifierNet, ClassifierScores, SlurpNet};
use crate::nn::adam::{Adam, AdamConfig};
use crate::nn::softmax::cross_entropy;
use crate::nn::{MlpWorkspace, ResidualMlp};
use crate::train::pwp::{run_parallel, Worker};

/// Closings as a network sees them: standardized features back to back, with their labels.
pub(super) struct Part {
    pub(super) x: Vec<f32>,
    combined: Vec<usize>,
    containers: Vec<usize>,
    substances: Vec<usize>,
}

impl Part {
    pub(super) fn gather(
        features: &[f32],
        width: usize,
        idx: &[usize],
        labels: &[usize],
        classes: &ClassList,
    ) -> Self {
        let mut x = Vec::with_capacity(idx.len() * width);
        for &i in idx {
            x.extend_from_slice(&features[i * width..(i + 1) * width]);
        }
        let combined: Vec<usize> = idx.iter().map(|&i| labels[i]).collect();
        Part {
            x,
            containers: combined.iter().map(|&k| classes.split(k).0).collect(),
            substances: combined.iter().map(|&k| classes.split(k).1).collect(),
            combined,
        }
    }

    pub(super) fn len(&self) -> usize {
        self.combined.len()
    }

    pub(super) fn is_empty(&self) -> bool {
        self.combined.is_empty()
    }
}

/// The network being trained with its scratch.
pub(super) enum Trainee {
    Robocap {
        mlp: ResidualMlp,
        workers: Vec<Worker>,
    },
    Slurp {
        net: SlurpNet,
        acts: SlurpActivations,
        grads: Vec<f32>,
    },
}

fn argmax(row: &[f32]) -> usize {
    let mut best = 0;
    for (i, v) in row.iter().enumerate() {
        if v.total_cmp(&row[best]).is_gt() {
            best = i;
        }
    }
    best
}

impl Trainee {
    pub(super) fn params(&self) -> &[f32] {
        match self {
            Trainee::Robocap { mlp, .. } => mlp.params(),
            Trainee::Slurp { net, .. } => net.params(),
        }
    }

    /// One full-batch step: forward, loss, backward, Adam. Returns the loss.
    pub(super) fn step(
        &mut self,
        part: &Part,
        x: &[f32],
        classes: &ClassList,
        adam: &mut Adam,
        cfg: &AdamConfig,
        lr: f32,
    ) -> f64 {
        match self {
            Trainee::Robocap { mlp, workers } => {
                let rows = part.len();
                let inputs = mlp.spec().inputs;
                let k = mlp.spec().outputs;
                let chunk = rows.div_ceil(workers.len());
                let ranges: Vec<(usize, usize)> = (0..workers.len())
                    .map(|i| ((i * chunk).min(rows), ((i + 1) * chunk).min(rows)))
                    .collect();
                let net = &*mlp;
                run_parallel(workers, &ranges, |w, (lo, hi)| {
                    if hi > lo {
                        net.forward_train(
                            &mut w.cache,
                            &x[lo * inputs..hi * inputs],
                            &[],
                            hi - lo,
                            true,
                            &mut w.rng,
                        );
                    }
                });
                let mut logits = Vec::with_capacity(rows * k);
                for (w, (lo, hi)) in workers.iter().zip(&ranges) {
                    if hi > lo {
                        logits.extend_from_slice(w.cache.outputs(net.spec()));
                    }
                }
                let mut dlogits = vec![0.0; rows * k];
                let loss = cross_entropy(&logits, &part.combined, k, Some(&mut dlogits));
                run_parallel(workers, &ranges, |w, (lo, hi)| {
                    w.grads.fill(0.0);
                    if hi > lo {
                        net.backward(&mut w.grads, &mut w.cache, &dlogits[lo * k..hi * k], &[]);
                    }
                });
                let parts: Vec<&[f32]> = workers.iter().map(|w| w.grads.as_slice()).collect();
                let threads = parts.len();
                adam.step_parts(cfg, lr, mlp.params_mut(), &parts, threads);
                loss
            }
            Trainee::Slurp { net, acts, grads } => {
                let rows = part.len();
                let (nc, ns) = (classes.containers.len(), classes.substances.len());
                let (zc, zs) = net.forward(acts, x, rows);
                let mut dc = vec![0.0; rows * nc];
                let mut ds = vec![0.0; rows * ns];
                let loss = cross_entropy(zc, &part.containers, nc, Some(&mut dc))
                    + cross_entropy(zs, &part.substances, ns, Some(&mut ds));
                grads.fill(0.0);
                net.backward(grads, acts, x, &dc, &ds);
                adam.step(cfg, lr, net.params_mut(), grads);
                loss
            }
        }
    }

    /// Loss and predicted combined class of every closing of `part`, without dropout.
    fn predict(&self, part: &Part, classes: &ClassList) -> (f64, Vec<usize>) {
        let rows = part.len();
        match self {
            Trainee::Robocap { mlp, .. } => {
                let mut ws = MlpWorkspace::new(mlp.spec(), rows.max(1));
                let k = mlp.spec().outputs;
                let logits = mlp.forward(&mut ws, &part.x, &[], rows);
                let loss = cross_entropy(logits, &part.combined, k, None);
                (loss, logits.chunks_exact(k).map(argmax).collect())
            }
            Trainee::Slurp { net, .. } => {
                let (nc, ns) = (classes.containers.len(), classes.substances.len());
                let mut acts = SlurpActivations::default();
                let (zc, zs) = net.forward(&mut acts, &part.x, rows);
                let loss = cross_entropy(zc, &part.containers, nc, None)
                    + cross_entropy(zs, &part.substances, ns, None);
                let predicted = zc
                    .chunks_exact(nc)
                    .zip(zs.chunks_exact(ns))
                    .map(|(c, s)| classes.combined(argmax(c), argmax(s)))
                    .collect();
                (loss, predicted)
            }
        }
    }

    pub(super) fn scores(
        &self,
        part: &Part,
        classes: &ClassList,
    ) -> (PassScores, ClassifierScores) {
        let (loss, predicted) = self.predict(part, classes);
        let s = ClassifierScores::from_pairs(classes, part.combined.iter().copied().zip(predicted));
        (
            PassScores {
                loss,
                container_accuracy: s.container_accuracy,
                substance_accuracy: s.substance_accuracy,
                overall_accuracy: s.overall_accuracy,
            },
            s,
        )
    }

    pub(super) fn with_params(&self, params: Vec<f32>) -> ClassifierNet {
        match self {
            Trainee::Robocap { mlp, .. } => {
                ClassifierNet::Robocap(ResidualMlp::from_params(*mlp.spec(), params))
            }
            Trainee::Slurp { net, .. } => {
                ClassifierNet::Slurp(SlurpNet::from_params(net.spec().clone(), params))
            }
        }
    }

    pub(super) fn set_params(&mut self, params: &[f32]) {
        match self {
            Trainee::Robocap { mlp, .. } => mlp.params_mut().copy_from_slice(params),
            Trainee::Slurp { net, .. } => net.params_mut().copy_from_slice(params),
        }
    }
}
