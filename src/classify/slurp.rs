//! The SLURP baseline as the RoboCAP paper ran it: two plain MLPs trained together.
//!
//! ```text
//! [f, f']                      -> container MLP 200-100-25 -> container logits z_c
//! [f, f', z_c]                 -> substance MLP 200-100-25 -> substance logits z_s
//! loss = CE(z_c, container) + CE(z_s, substance)
//! ```
//! `f` is the closing's 2000 standardized counts, `f'` their time gradient (standardized the
//! same way). The substance MLP reads the container logits themselves, so its loss also trains
//! the container MLP through them. Both networks live in one flat buffer (container first), as
//! every robocap model, so Adam and the safetensors writer see one slice.

use crate::nn::bounds::BoundsError;
use crate::nn::mlp::TensorSlot;
use crate::nn::plain::{PlainActivations, PlainMlpSpec};
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Shape of a SLURP network; stored in its model card.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SlurpSpec {
    /// Input features (`[f, f']`: 2 x samples x electrodes).
    pub inputs: usize,
    /// Hidden widths of each MLP (the paper: 200, 100, 25).
    pub hidden: Vec<usize>,
    /// Container classes.
    pub containers: usize,
    /// Substance classes.
    pub substances: usize,
}

impl SlurpSpec {
    /// The paper's SLURP for `inputs` features.
    pub fn paper(inputs: usize, containers: usize, substances: usize) -> Self {
        SlurpSpec {
            inputs,
            hidden: vec![200, 100, 25],
            containers,
            substances,
        }
    }

    /// Checks every width and the parameter count within [`crate::nn::bounds`] with checked
    /// arithmetic, before any layout; the message names the field under `field`.
    pub fn check_bounds(&self, field: &str) -> Result<usize, BoundsError> {
        use crate::nn::bounds::{
            add_params, bounded, layer_params, MAX_LAYERS, MAX_ROWS, MAX_WIDTH,
        };
        bounded(&format!("{field}.inputs"), self.inputs, MAX_WIDTH)?;
        bounded(&format!("{field}.containers"), self.containers, MAX_ROWS)?;
        bounded(&format!("{field}.substances"), self.substances, MAX_ROWS)?;
        if self.hidden.len() > MAX_LAYERS {
            return Err(BoundsError::TooManyLayers {
                field: format!("{field}.hidden"),
                layers: self.hidden.len(),
            });
        }
        for (i, w) in self.hidden.iter().enumerate() {
            bounded(&format!("{field}.hidden[{i}]"), *w, MAX_WIDTH)?;
        }
        let c = layer_params(
            &format!("{field} (container MLP)"),
            &self.container_mlp().widths,
        )?;
        let s = layer_params(
            &format!("{field} (substance MLP)"),
            &self.substance_mlp().widths,
        )?;
        add_params(field, c, Some(s))
    }

    /// The container MLP: `[f, f']` -> hidden -> container logits.
    pub fn container_mlp(&self) -> PlainMlpSpec {
        let mut widths = vec![self.inputs];
        widths.extend(&self.hidden);
        widths.push(self.containers);
        PlainMlpSpec { widths }
    }

    /// The substance MLP: `[f, f', container logits]` -> hidden -> substance logits.
    pub fn substance_mlp(&self) -> PlainMlpSpec {
        let mut widths = vec![self.inputs + self.containers];
        widths.extend(&self.hidden);
        widths.push(self.substances);
        PlainMlpSpec { widths }
    }

    /// Total parameters (container MLP, then substance MLP).
    pub fn param_count(&self) -> usize {
        self.container_mlp().param_count() + self.substance_mlp().param_count()
    }

    /// Every tensor: `container.layers.<i>.*`, then `substance.layers.<i>.*`.
    pub fn tensors(&self) -> Vec<TensorSlot> {
        let c = self.container_mlp();
        let mut t = c.tensors("container", 0);
        t.extend(self.substance_mlp().tensors("substance", c.param_count()));
        t
    }
}

/// A SLURP network: its shape and its parameters in one flat buffer.
#[derive(Debug, Clone)]
pub struct SlurpNet {
    spec: SlurpSpec,
    container: PlainMlpSpec,
    substance: PlainMlpSpec,
    params: Vec<f32>,
}

impl SlurpNet {
    /// Fresh parameters, PyTorch's default `nn.Linear` init.
    pub fn init(spec: SlurpSpec, rng: &mut Rng) -> Self {
        let mut params = vec![0.0; spec.param_count()];
        let c = spec.container_mlp();
        let (pc, ps) = params.split_at_mut(c.param_count());
        c.init(pc, rng);
        spec.substance_mlp().init(ps, rng);
        Self::from_params(spec, params)
    }

    /// Wraps a flat buffer laid out as [`SlurpSpec::tensors`].
    ///
    /// # Panics
    /// When its length differs from [`SlurpSpec::param_count`].
    pub fn from_params(spec: SlurpSpec, params: Vec<f32>) -> Self {
        assert_eq!(params.len(), spec.param_count(), "parameter buffer length");
        SlurpNet {
            container: spec.container_mlp(),
            substance: spec.substance_mlp(),
            spec,
            params,
        }
    }

    /// The shape.
    pub fn spec(&self) -> &SlurpSpec {
        &self.spec
    }

    /// The flat parameter buffer.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// The flat parameter buffer, for the optimizer.
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    fn split_params(&self) -> (&[f32], &[f32]) {
        self.params.split_at(self.container.param_count())
    }

    /// Both networks over `batch` samples (`x: [batch, inputs]`), keeping what backward needs
    /// in `acts`; returns `(container logits [batch, containers], substance logits
    /// [batch, substances])`. Allocates nothing once `acts` has held a batch this large (the
    /// predictor sizes it at construction).
    #[track_caller]
    pub fn forward<'a>(
        &self,
        acts: &'a mut SlurpActivations,
        x: &[f32],
        batch: usize,
    ) -> (&'a [f32], &'a [f32]) {
        let (n_in, n_c) = (self.spec.inputs, self.spec.containers);
        let (pc, ps) = self.split_params();
        acts.reserve(&self.spec, batch);
        acts.batch = batch;
        let zc = self.container.forward(pc, &mut acts.container, x, batch);
        let width = n_in + n_c;
        for b in 0..batch {
            let dst = &mut acts.concat[b * width..(b + 1) * width];
            dst[..n_in].copy_from_slice(&x[b * n_in..(b + 1) * n_in]);
            dst[n_in..].copy_from_slice(&zc[b * n_c..(b + 1) * n_c]);
        }
        self.substance.forward(
            ps,
            &mut acts.substance,
            &acts.concat[..batch * width],
            batch,
        );
        acts.logits(&self.spec)
    }

    /// Backward of the last [`forward`](Self::forward) on `x`: given the loss gradients with
    /// respect to both logits, accumulates every parameter gradient into `grads` (same layout
    /// as the parameters). The substance loss reaches the container MLP through the container
    /// logits the substance MLP read.
    pub fn backward(
        &self,
        grads: &mut [f32],
        acts: &mut SlurpActivations,
        x: &[f32],
        d_container: &[f32],
        d_substance: &[f32],
    ) {
        let (n_in, n_c) = (self.spec.inputs, self.spec.containers);
        let batch = acts.batch;
        assert_eq!(grads.len(), self.params.len(), "gradient buffer layout");
        let (pc, ps) = self.split_params();
        let (gc, gs) = grads.split_at_mut(self.container.param_count());
        let SlurpActivations {
            container,
            substance,
            concat,
            d_logits,
            ..
        } = acts;
        let d_logits = &mut d_logits[..batch * n_c];
        self.substance.backward(
            ps,
            gs,
            substance,
            &concat[..batch * (n_in + n_c)],
            d_substance,
            Some((&mut *d_logits, n_in..n_in + n_c)),
        );
        for (d, own) in d_logits.iter_mut().zip(&d_container[..batch * n_c]) {
            *d += *own;
        }
        self.container
            .backward(pc, gc, container, x, d_logits, None);
    }
}

/// Activations of both networks, the substance MLP's input and the gradient into the container
/// logits. Grows to the largest batch seen, then is reused.
#[derive(Debug, Clone, Default)]
pub struct SlurpActivations {
    batch: usize,
    capacity: usize,
    container: PlainActivations,
    substance: PlainActivations,
    concat: Vec<f32>,
    d_logits: Vec<f32>,
}

impl SlurpActivations {
    /// Buffers for batches up to `capacity` (the only allocation inference makes).
    pub fn new(spec: &SlurpSpec, capacity: usize) -> Self {
        let mut a = SlurpActivations::default();
        a.reserve(spec, capacity);
        a
    }

    fn reserve(&mut self, spec: &SlurpSpec, batch: usize) {
        if batch <= self.capacity && !self.concat.is_empty() {
            return;
        }
        let cap = batch.max(1);
        self.capacity = cap;
        self.container = PlainActivations::new(&spec.container_mlp(), cap);
        self.substance = PlainActivations::new(&spec.substance_mlp(), cap);
        self.concat = vec![0.0; cap * (spec.inputs + spec.containers)];
        self.d_logits = vec![0.0; cap * spec.containers];
    }

    /// Both logits of the last forward.
    fn logits(&self, spec: &SlurpSpec) -> (&[f32], &[f32]) {
        (
            self.container.outputs(self.batch * spec.containers),
            self.substance.outputs(self.batch * spec.substances),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::softmax::cross_entropy;
    use crate::nn::testing::{finite_diff, SmallRng};

    fn spec() -> SlurpSpec {
        SlurpSpec {
            inputs: 6,
            hidden: vec![5, 4],
            containers: 3,
            substances: 4,
        }
    }

    fn joint_loss(net: &SlurpNet, x: &[f32], lc: &[usize], ls: &[usize]) -> f64 {
        let mut acts = SlurpActivations::default();
        let (zc, zs) = net.forward(&mut acts, x, lc.len());
        cross_entropy(zc, lc, 3, None) + cross_entropy(zs, ls, 4, None)
    }

    /// The joint loss's gradient, through both MLPs and the container logits the substance
    /// MLP reads, against finite differences of every parameter.
    #[test]
    fn joint_backward_matches_finite_differences() {
        let s = spec();
        let net = SlurpNet::init(s.clone(), &mut Rng::seed_from_u64(3));
        let batch = 4;
        let x: Vec<f32> = SmallRng(7)
            .vec(batch * s.inputs)
            .iter()
            .map(|v| 2.0 * v)
            .collect();
        let (lc, ls) = ([0, 2, 1, 2], [3, 0, 1, 3]);
        let mut acts = SlurpActivations::default();
        let (zc, zs) = net.forward(&mut acts, &x, batch);
        let (zc, zs) = (zc.to_vec(), zs.to_vec());
        let mut dc = vec![0.0; zc.len()];
        let mut ds = vec![0.0; zs.len()];
        cross_entropy(&zc, &lc, 3, Some(&mut dc));
        cross_entropy(&zs, &ls, 4, Some(&mut ds));
        let mut grads = vec![0.0; s.param_count()];
        net.backward(&mut grads, &mut acts, &x, &dc, &ds);
        let numeric = finite_diff(net.params(), |p| {
            joint_loss(&SlurpNet::from_params(s.clone(), p.to_vec()), &x, &lc, &ls)
        });
        let bad: Vec<usize> = (0..grads.len())
            .filter(|&i| (grads[i] - numeric[i]).abs() > 2e-2 * numeric[i].abs().max(0.05))
            .collect();
        assert!(
            bad.len() * 50 <= grads.len(),
            "{} of {} gradients disagree, first {:?}: {:?} vs {:?}",
            bad.len(),
            grads.len(),
            bad.first(),
            bad.first().map(|&i| grads[i]),
            bad.first().map(|&i| numeric[i])
        );

        // The substance loss alone trains the container MLP (through its logits).
        let mut only_substance = vec![0.0; s.param_count()];
        net.forward(&mut acts, &x, batch);
        net.backward(
            &mut only_substance,
            &mut acts,
            &x,
            &vec![0.0; dc.len()],
            &ds,
        );
        let container_params = s.container_mlp().param_count();
        assert!(
            only_substance[..container_params]
                .iter()
                .any(|g| g.abs() > 1e-6),
            "no gradient reached the container MLP from the substance loss"
        );
    }

    #[test]
    fn tensors_tile_the_buffer_in_order() {
        let s = SlurpSpec::paper(4000, 9, 9);
        let t = s.tensors();
        assert_eq!(t[0].name, "container.layers.0.weight");
        assert_eq!(t[0].shape, vec![200, 4000]);
        let first_substance = t.iter().find(|t| t.name.starts_with("substance")).unwrap();
        assert_eq!(first_substance.name, "substance.layers.0.weight");
        assert_eq!(first_substance.shape, vec![200, 4009]);
        assert_eq!(t.last().unwrap().shape, vec![9]);
        let end = t.last().map(|t| t.offset + t.len()).unwrap();
        assert_eq!(end, s.param_count());
    }
}
