//! Allocation-free classification of one closing: what `robocap classify` and
//! `pour --substance auto` call.
//!
//! ```no_run
//! use robocap::classify::ClassifierPredictor;
//! # fn closing() -> Vec<[f32; 10]> { vec![[600.0; 10]; 200] }
//! let mut predictor = ClassifierPredictor::load("models/classifier.safetensors".as_ref())?;
//! let rows: Vec<[f32; 10]> = closing(); // 200 samples of e0..e9, oldest first
//! let result = predictor.classify(&rows)?;
//! for c in result.top(3) {
//!     println!("{} {} {:.3}", result.container_name(c), result.substance_name(c), c.probability);
//! }
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//! Every buffer is allocated by [`ClassifierPredictor::new`]; [`classify`] allocates nothing,
//! takes no lock and never panics on bad input (a closing of the wrong length or with a
//! non-finite count is a [`ClosingError`]).
//!
//! [`classify`]: ClassifierPredictor::classify

use super::card::ClassifierCard;
use super::classes::ClassList;
use super::model::{ClassifierModel, ClassifierNet};
use super::slurp::SlurpActivations;
use crate::dataset::ELECTRODES;
use crate::nn::softmax::softmax_rows;
use crate::nn::MlpWorkspace;
use crate::pwp::ModelError;
use std::path::Path;

/// Why a closing could not be classified. Small and `Copy`: it is returned on the hot path.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ClosingError {
    /// The closing has another number of samples than the model reads.
    #[error("the closing has {found} samples, the model reads {expected}")]
    WrongLength {
        /// Samples the model reads.
        expected: usize,
        /// Samples given.
        found: usize,
    },
    /// A count is NaN or infinite.
    #[error("the count of electrode e{electrode} at sample {sample} is not finite")]
    NonFinite {
        /// Sample index (0 = oldest).
        sample: usize,
        /// Electrode index.
        electrode: usize,
    },
    /// The network produced a non-finite probability (broken weights).
    #[error("the network's output is not finite")]
    NonFiniteOutput,
}

/// One combined class with its probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Candidate {
    /// Container class (index into [`ClassList::containers`]).
    pub container: usize,
    /// Substance class (index into [`ClassList::substances`]).
    pub substance: usize,
    /// Probability of this container with this substance.
    pub probability: f32,
}

/// The result of one closing, borrowed from the predictor until its next call.
#[derive(Debug, Clone, Copy)]
pub struct Classification<'p> {
    ranked: &'p [Candidate],
    containers: &'p [f32],
    substances: &'p [f32],
    classes: &'p ClassList,
}

impl<'p> Classification<'p> {
    /// The most probable combination: the prediction the paper's accuracies are read off.
    pub fn best(&self) -> Candidate {
        self.ranked[0]
    }

    /// The `k` most probable combinations, most probable first (all of them if `k` is larger).
    pub fn top(&self, k: usize) -> &'p [Candidate] {
        &self.ranked[..k.min(self.ranked.len())]
    }

    /// Probability of each container (summed over substances), in class order.
    pub fn container_probabilities(&self) -> &'p [f32] {
        self.containers
    }

    /// Probability of each substance (summed over containers), in class order.
    pub fn substance_probabilities(&self) -> &'p [f32] {
        self.substances
    }

    /// The class lists.
    pub fn classes(&self) -> &'p ClassList {
        self.classes
    }

    /// Container name of a candidate.
    pub fn container_name(&self, c: &Candidate) -> &'p str {
        &self.classes.containers[c.container]
    }

    /// Substance name of a candidate.
    pub fn substance_name(&self, c: &Candidate) -> &'p str {
        &self.classes.substances[c.substance]
    }
}

/// Network scratch, allocated once.
#[derive(Debug, Clone)]
enum Scratch {
    Robocap(MlpWorkspace),
    Slurp(SlurpActivations),
}

/// Runs a [`ClassifierModel`] on raw closings with every buffer allocated up front.
#[derive(Debug, Clone)]
pub struct ClassifierPredictor {
    model: ClassifierModel,
    scratch: Scratch,
    features: Vec<f32>,
    joint: Vec<f32>,
    containers: Vec<f32>,
    substances: Vec<f32>,
    ranked: Vec<Candidate>,
}

impl ClassifierPredictor {
    /// Wraps a model, allocating every buffer a classification needs.
    ///
    /// # Panics
    /// When the card and the network disagree (a model built by hand against its card; one
    /// from [`ClassifierModel::load`] or the trainer never does). This is set-up, not the hot
    /// path: [`classify`](Self::classify) itself never panics.
    #[track_caller]
    pub fn new(model: ClassifierModel) -> Self {
        let card = &model.card;
        if let Err(e) = model.check() {
            panic!("classifier model: {e}");
        }
        let scratch = match &model.net {
            ClassifierNet::Robocap(m) => Scratch::Robocap(MlpWorkspace::new(m.spec(), 1)),
            ClassifierNet::Slurp(s) => Scratch::Slurp(SlurpActivations::new(s.spec(), 1)),
        };
        let (nc, ns) = (card.classes.containers.len(), card.classes.substances.len());
        ClassifierPredictor {
            features: vec![0.0; card.input_len()],
            joint: vec![0.0; nc * ns],
            containers: vec![0.0; nc],
            substances: vec![0.0; ns],
            ranked: Vec::with_capacity(nc * ns),
            scratch,
            model,
        }
    }

    /// Loads weights and card ([`ClassifierModel::load`]) and wraps them.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        ClassifierModel::load(path).map(Self::new)
    }

    /// The model.
    pub fn model(&self) -> &ClassifierModel {
        &self.model
    }

    /// The model's card.
    pub fn card(&self) -> &ClassifierCard {
        &self.model.card
    }

    /// Container and substance names in class order.
    pub fn classes(&self) -> &ClassList {
        &self.model.card.classes
    }

    /// Samples per closing the model reads (200).
    pub fn samples(&self) -> usize {
        self.model.card.samples
    }

    /// Reads every cache line of the weights once, so that a classification soon after finds
    /// them in cache (as [`crate::pwp::PwpPredictor::warm`]). Returns a value depending on
    /// every line, so the reads are not optimized away.
    pub fn warm(&self) -> f32 {
        const LINE: usize = 16;
        let sum: f32 = self.model.net.params().chunks(LINE).map(|c| c[0]).sum();
        std::hint::black_box(sum)
    }

    /// Classifies one closing: `samples()` rows of e0..e9, oldest first, raw counts. Allocates
    /// nothing; the result borrows the predictor's buffers until the next call.
    pub fn classify(
        &mut self,
        closing: &[[f32; ELECTRODES]],
    ) -> Result<Classification<'_>, ClosingError> {
        let card = &self.model.card;
        if closing.len() != card.samples {
            return Err(ClosingError::WrongLength {
                expected: card.samples,
                found: closing.len(),
            });
        }
        for (sample, row) in closing.iter().enumerate() {
            if let Some(electrode) = row.iter().position(|v| !v.is_finite()) {
                return Err(ClosingError::NonFinite { sample, electrode });
            }
        }
        card.network.input().write(closing, &mut self.features);
        card.normalization.apply(&mut self.features);
        let (nc, ns) = (self.containers.len(), self.substances.len());
        match (&self.model.net, &mut self.scratch) {
            (ClassifierNet::Robocap(mlp), Scratch::Robocap(ws)) => {
                let logits = mlp.forward(ws, &self.features, &[], 1);
                self.joint.copy_from_slice(logits);
                softmax_rows(&mut self.joint, nc * ns);
                self.containers.fill(0.0);
                self.substances.fill(0.0);
                for (k, p) in self.joint.iter().enumerate() {
                    self.containers[k / ns] += p;
                    self.substances[k % ns] += p;
                }
            }
            (ClassifierNet::Slurp(net), Scratch::Slurp(acts)) => {
                // Two heads: the joint probability is the product of their softmaxes.
                let (zc, zs) = net.forward(acts, &self.features, 1);
                self.containers.copy_from_slice(zc);
                self.substances.copy_from_slice(zs);
                softmax_rows(&mut self.containers, nc);
                softmax_rows(&mut self.substances, ns);
                for (k, p) in self.joint.iter_mut().enumerate() {
                    *p = self.containers[k / ns] * self.substances[k % ns];
                }
            }
            _ => unreachable!("scratch is built for the model's network"),
        }
        if self.joint.iter().any(|p| !p.is_finite()) {
            return Err(ClosingError::NonFiniteOutput);
        }
        self.ranked.clear();
        for (k, &probability) in self.joint.iter().enumerate() {
            self.ranked.push(Candidate {
                container: k / ns,
                substance: k % ns,
                probability,
            });
        }
        // In place (no allocation); ties keep class order so the result is deterministic.
        self.ranked.sort_unstable_by(|a, b| {
            b.probability
                .total_cmp(&a.probability)
                .then((a.container, a.substance).cmp(&(b.container, b.substance)))
        });
        Ok(Classification {
            ranked: &self.ranked,
            containers: &self.containers,
            substances: &self.substances,
            classes: &self.model.card.classes,
        })
    }
}
