//! Forward and backward passes of an ensemble of ReLU MLPs, each member with its own weights.
//!
//! Member `m` maps an input row `x` (`dims[0]` wide) through hidden layers
//! `h_{l+1} = relu(h_l W_l[m] + b_l[m])` and an output layer `y = h_L W_L[m] + b_L[m]`
//! (`dims[L+1]` wide, no activation). The hidden layers' products take operands of the
//! workspace's [`Operand`] type (the input, the activations, the weights rounded to it: bfloat16
//! by default, or float32) with float32 sums; biases, ReLUs and the output layer are float32
//! (the output layer reads the activations, widened). The backward pass rounds each layer's
//! gradient to the operands for its two products and keeps the bias gradients float32. With
//! bfloat16 operands this is the arithmetic of torch's bfloat16 matrix products without the
//! intermediate roundings of the sums; with float32 ones, torch's float32 arithmetic up to the
//! order of the sums.
//!
//! A [`Workspace`] holds what the backward pass needs from the forward pass (the activations,
//! transposed for the weights' gradients, and the weights packed for the products), so that
//! one forward pass that keeps them is followed by any number of backward calls.
//!
//! Array layouts, all row-major float32: inputs `(inputs, batch, dims[0])`, `inputs` a divisor
//! of `members`, member `m` reading input `m % inputs` (one input can feed every member, or
//! each agent's input both of its critics), weights of layer `l` `(members, dims[l], dims[l+1])`, biases
//! `(members, dims[l+1])`, outputs `(members, batch, dims[L+1])`.

use crate::gemm::{gemm, Kernel, Simd, TILE};
use crate::layout::{pair_rows, pair_rows_f32};
use crate::operand::Operand;
pub use crate::threads::Threads;

/// An error in the shapes handed to a pass.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MlpError {
    /// A size that must be positive, or a layer list too short.
    #[error("{0}")]
    Shape(String),
    /// A backward pass without a saved forward pass.
    #[error(
        "backward: no forward pass kept what it needs (the last one kept nothing, or none ran)"
    )]
    NothingSaved,
}

/// The sizes of an ensemble MLP and of the batch it runs on.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct MlpShape {
    /// Independent networks.
    pub members: usize,
    /// Rows per member.
    pub batch: usize,
    /// Layer widths: input, hidden layers (at least one), output.
    pub dims: Vec<usize>,
    /// Every hidden layer normalised over its units before the ReLU (no learned scale or
    /// shift): `(z - mean) / sqrt(var + 1e-5)`, torch's `layer_norm` without weights.
    pub layer_norm: bool,
}

impl MlpShape {
    /// Checks that every size is positive and that there is at least one hidden layer.
    pub fn new(members: usize, batch: usize, dims: Vec<usize>) -> Result<Self, MlpError> {
        if members == 0 || batch == 0 {
            return Err(MlpError::Shape(format!(
                "members and batch must be positive, got {members} and {batch}"
            )));
        }
        if dims.len() < 3 || dims.contains(&0) {
            return Err(MlpError::Shape(format!(
                "dims: expected [input, hidden..., output] with at least one hidden layer, all positive, got {dims:?}"
            )));
        }
        Ok(MlpShape {
            members,
            batch,
            dims,
            layer_norm: false,
        })
    }

    /// The same sizes, with or without layer normalisation.
    pub fn with_layer_norm(mut self, layer_norm: bool) -> Self {
        self.layer_norm = layer_norm;
        self
    }

    /// Hidden layers (the layers computed with the fused products).
    pub fn hidden_layers(&self) -> usize {
        self.dims.len() - 2
    }

    /// Weight count of layer `l` per member.
    pub fn weight_len(&self, l: usize) -> usize {
        self.dims[l] * self.dims[l + 1]
    }
}

fn round_up(x: usize) -> usize {
    x.div_ceil(TILE) * TILE
}

/// The padded widths `pd[0..=L]` of `shape` for operands `E` on `kernel`: the input to the
/// granule of `E`'s products there, the hidden widths to [`TILE`] (their transposes work in
/// blocks of 16 pairs).
fn padded_dims<E: Operand>(shape: &MlpShape, kernel: Kernel) -> Vec<usize> {
    let g = E::granule(kernel);
    let hidden = &shape.dims[1..=shape.hidden_layers()];
    std::iter::once(shape.dims[0].div_ceil(g) * g)
        .chain(hidden.iter().map(|&d| round_up(d)))
        .collect()
}

/// Buffers of one ensemble MLP's passes at one shape (allocated once, reused by every call),
/// for products of operands `E` (`u16`: bfloat16, the default; `f32`: float32; see
/// [`crate::operand`]).
pub struct Workspace<E: Operand = u16> {
    shape: MlpShape,
    kernel: Kernel,
    /// the batch rounded up to the tile size, and the widths `dims[0..=L]` padded
    /// ([`padded_dims`])
    pb: usize,
    pd: Vec<usize>,
    /// per input (up to `members` of them): its rows of operands and their transpose
    inputs: Vec<InputBufs<E>>,
    members: Vec<MemberBufs<E>>,
    /// one per thread
    scratch: Vec<Scratch<E>>,
    threads: Threads,
    saved: Option<Saved>,
}

/// One network input, as the members reading it see it.
struct InputBufs<E: Operand> {
    /// rows of operands `(pb, pd[0])`
    rows: Vec<E>,
    /// the rows transposed `(pd[0], pb)` (stored as pairs), for the first layer's weights'
    /// gradient
    cols: Vec<E::Pair>,
}

/// What one member's backward pass needs from its forward pass.
struct MemberBufs<E: Operand> {
    /// per layer `l in 1..=L`: the input rows of layer `l` `(pb, pd[l])` as operands (index 0
    /// unused: the first layer reads the member's input)
    rows: Vec<Vec<E>>,
    /// per hidden layer `l in 1..L`: its input transposed `(pd[l], pb)` (index 0 unused)
    cols: Vec<Vec<E::Pair>>,
    /// per hidden layer `l`: `W_l^T` paired `(pd[l+1] / 2, pd[l])`, for the input's gradient
    wt_pairs: Vec<Vec<E::Pair>>,
    /// the output layer's weights transposed `(dims[L+1], dims[L])`, as the forward pass saw them
    w_out: Vec<f32>,
    /// per hidden layer, with layer normalisation: the normalised pre-activations
    /// `(pb, pd[l+1])` and each row's `1 / std` `(pb)`
    xhat: Vec<Vec<f32>>,
    inv_std: Vec<Vec<f32>>,
    /// the input's gradient `(pb, pd[0])` of the last backward pass, before the members
    /// sharing an input are summed
    dx: Vec<f32>,
}

/// One thread's scratch buffers.
pub(crate) struct Scratch<E: Operand> {
    w_pairs: Vec<E::Pair>,
    w_rows: Vec<E::Pair>,
    x_pairs: Vec<E::Pair>,
    c: Vec<f32>,
    c_next: Vec<f32>,
    dz_rows: Vec<E>,
    dz_pairs: Vec<E::Pair>,
    g: Vec<f32>,
}

impl<E: Operand> Scratch<E> {
    fn new(pb: usize, widest: usize, out_len: usize) -> Scratch<E> {
        let pairs = |n: usize| vec![E::Pair::default(); n];
        Scratch {
            w_pairs: pairs(widest * widest / 2),
            w_rows: pairs(widest * widest / 2),
            x_pairs: pairs(pb * widest / 2),
            c: vec![0.0; pb * widest],
            c_next: vec![0.0; pb * widest],
            dz_rows: vec![E::default(); pb * widest],
            dz_pairs: pairs(pb * widest / 2),
            g: vec![0.0; (widest * widest).max(out_len)],
        }
    }
}

/// The sizes and the kernel, read by every member's pass.
#[derive(Clone, Copy)]
struct Ctx<'a> {
    dims: &'a [usize],
    pd: &'a [usize],
    pb: usize,
    batch: usize,
    kernel: Kernel,
    layer_norm: bool,
}

#[derive(Clone, Copy)]
pub(crate) struct Saved {
    inputs: usize,
    param_grad: bool,
    input_grad: bool,
}

/// Where a backward pass writes the parameters' gradients (overwritten): per layer, weights
/// `(members, dims[l], dims[l+1])` and biases `(members, dims[l+1])`.
pub struct ParamGrads<'a> {
    pub weights: Vec<&'a mut [f32]>,
    pub biases: Vec<&'a mut [f32]>,
}

/// What a forward pass keeps for a backward pass.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Keep {
    /// for the parameters' gradients
    pub param_grad: bool,
    /// for the input's gradient
    pub input_grad: bool,
}

impl Keep {
    /// Nothing: a forward pass only.
    pub const NOTHING: Keep = Keep {
        param_grad: false,
        input_grad: false,
    };
}

impl Workspace {
    /// Buffers for `shape` with bfloat16 operands, computing with `kernel` ([`Kernel::detect`]
    /// for the fastest), on the caller's thread (see [`Workspace::set_threads`]).
    pub fn new(shape: MlpShape, kernel: Kernel) -> Workspace {
        Workspace::with_operands(shape, kernel)
    }
}

impl<E: Operand> Workspace<E> {
    /// Buffers for `shape` with operands `E` (`Workspace::<f32>::with_operands` for float32),
    /// computing with `kernel`, or for float32 with its vector level's FMA kernel
    /// ([`Operand::kernel_for`]), on the caller's thread (see [`Workspace::set_threads`]).
    pub fn with_operands(shape: MlpShape, kernel: Kernel) -> Workspace<E> {
        let kernel = E::kernel_for(kernel);
        let l_out = shape.hidden_layers();
        let pb = round_up(shape.batch);
        let pd = padded_dims::<E>(&shape, kernel);
        let widest = *pd.iter().max().unwrap();
        let out_len = shape.weight_len(l_out);
        let inputs = (0..shape.members)
            .map(|_| InputBufs {
                rows: vec![E::default(); pb * pd[0]],
                cols: vec![E::Pair::default(); pd[0] * pb / 2],
            })
            .collect();
        let ln = shape.layer_norm;
        let members = (0..shape.members)
            .map(|_| MemberBufs {
                rows: (0..=l_out)
                    .map(|l| vec![E::default(); if l == 0 { 0 } else { pb * pd[l] }])
                    .collect(),
                cols: (0..l_out)
                    .map(|l| vec![E::Pair::default(); if l == 0 { 0 } else { pd[l] * pb / 2 }])
                    .collect(),
                wt_pairs: (0..l_out)
                    .map(|l| vec![E::Pair::default(); pd[l + 1] / 2 * pd[l]])
                    .collect(),
                w_out: vec![0.0; out_len],
                xhat: (0..l_out)
                    .map(|l| vec![0.0; if ln { pb * pd[l + 1] } else { 0 }])
                    .collect(),
                inv_std: (0..l_out)
                    .map(|_| vec![0.0; if ln { pb } else { 0 }])
                    .collect(),
                dx: vec![0.0; pb * pd[0]],
            })
            .collect();
        Workspace {
            kernel,
            pb,
            inputs,
            members,
            scratch: vec![Scratch::new(pb, widest, out_len)],
            threads: Threads::default(),
            saved: None,
            pd,
            shape,
        }
    }

    /// Spreads the members over `threads` from now on (the results do not change).
    pub fn set_threads(&mut self, threads: Threads) {
        let widest = *self.pd.iter().max().unwrap();
        let out_len = self.shape.weight_len(self.shape.hidden_layers());
        self.scratch = (0..threads.count())
            .map(|_| Scratch::new(self.pb, widest, out_len))
            .collect();
        self.threads = threads;
    }

    /// How many threads the passes run on.
    pub fn threads(&self) -> usize {
        self.threads.count()
    }

    /// The shape these buffers are for.
    pub fn shape(&self) -> &MlpShape {
        &self.shape
    }

    /// The kernel the products run on.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// `"bf16"` or `"fp32"`: the products' operands.
    pub fn operands(&self) -> &'static str {
        E::NAME
    }

    #[inline(always)]
    fn check_len(what: &str, got: usize, want: usize) -> Result<(), MlpError> {
        if got != want {
            return Err(MlpError::Shape(format!(
                "{what}: expected {want} values, got {got}"
            )));
        }
        Ok(())
    }

    /// The forward pass: `out` `(members, batch, dims[L+1])` from `x` `(inputs, batch,
    /// dims[0])`, `inputs` dividing `members` (member `m` reads input `m % inputs`), keeping
    /// what the backward passes named in `keep` need.
    pub fn forward(
        &mut self,
        x: &[f32],
        inputs: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        out: &mut [f32],
        keep: Keep,
    ) -> Result<(), MlpError> {
        self.check_forward(x, inputs, weights, biases, out)?;
        match self.kernel.simd() {
            // SAFETY (both): the kernel token guarantees the level's features (see `Kernel`)
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { self.forward_avx512(x, inputs, weights, biases, out, keep) },
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { self.forward_avx2(x, inputs, weights, biases, out, keep) },
            _ => self.forward_loops(x, inputs, weights, biases, out, keep),
        }
        Ok(())
    }

    /// The shapes of a forward pass's arguments.
    pub(crate) fn check_forward(
        &self,
        x: &[f32],
        inputs: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        out: &[f32],
    ) -> Result<(), MlpError> {
        let s = &self.shape;
        let layers = s.dims.len() - 1;
        if weights.len() != layers || biases.len() != layers {
            return Err(MlpError::Shape(format!(
                "weights, biases: expected {layers} layers, got {} and {}",
                weights.len(),
                biases.len()
            )));
        }
        if inputs == 0 || !s.members.is_multiple_of(inputs) {
            return Err(MlpError::Shape(format!(
                "inputs: expected a divisor of members ({}), got {inputs}",
                s.members
            )));
        }
        Self::check_len("x", x.len(), inputs * s.batch * s.dims[0])?;
        for l in 0..layers {
            Self::check_len(
                &format!("weights[{l}]"),
                weights[l].len(),
                s.members * s.weight_len(l),
            )?;
            Self::check_len(
                &format!("biases[{l}]"),
                biases[l].len(),
                s.members * s.dims[l + 1],
            )?;
        }
        Self::check_len("out", out.len(), s.members * s.batch * s.dims[layers])
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn forward_avx2(
        &mut self,
        x: &[f32],
        inputs: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        out: &mut [f32],
        keep: Keep,
    ) {
        self.forward_loops(x, inputs, weights, biases, out, keep)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq")]
    unsafe fn forward_avx512(
        &mut self,
        x: &[f32],
        inputs: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        out: &mut [f32],
        keep: Keep,
    ) {
        self.forward_loops(x, inputs, weights, biases, out, keep)
    }

    /// The loops of [`Workspace::forward`] (checked arguments), inlined into copies compiled
    /// for AVX-512 and for AVX2 (the same arithmetic: no sum is reordered, no product fused):
    /// the inputs converted, then the members, spread over the threads.
    #[inline(always)]
    fn forward_loops(
        &mut self,
        x: &[f32],
        inputs: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        out: &mut [f32],
        keep: Keep,
    ) {
        let mut scratch = std::mem::take(&mut self.scratch);
        let threads = self.threads.clone();
        self.prepare_forward(x, inputs, keep, &mut scratch[0]);
        let tasks = self.forward_tasks(inputs, weights, biases, out, keep);
        run_tasks(&threads, &mut scratch, tasks);
        self.scratch = scratch;
    }

    /// The first part of a forward pass (checked arguments, see [`Workspace::check_forward`]),
    /// on the caller's thread: the inputs converted to operands (and transposed, for the
    /// weights' gradients), what is kept noted. [`Workspace::forward_tasks`] is the rest.
    #[inline(always)]
    pub(crate) fn prepare_forward(
        &mut self,
        x: &[f32],
        inputs: usize,
        keep: Keep,
        s: &mut Scratch<E>,
    ) {
        let (batch, dims, pd, pb) = (self.shape.batch, &self.shape.dims, &self.pd, self.pb);
        let avx512 = self.kernel.simd() == Simd::Avx512;
        self.saved = None;
        for (m, input) in self.inputs[..inputs].iter_mut().enumerate() {
            let xm = &x[m * batch * dims[0]..(m + 1) * batch * dims[0]];
            to_operand_rows(&mut input.rows, xm, batch, dims[0], pd[0]);
            if keep.param_grad {
                transposed_rows(
                    &mut input.cols,
                    &mut s.x_pairs,
                    &input.rows,
                    pb,
                    pd[0],
                    avx512,
                );
            }
        }
        if keep.param_grad || keep.input_grad {
            self.saved = Some(Saved {
                inputs,
                param_grad: keep.param_grad,
                input_grad: keep.input_grad,
            });
        }
    }

    /// The members' shares of the forward pass [`Workspace::prepare_forward`] began, one task
    /// per member, to run on any threads (see [`run_tasks`]) before the next pass.
    pub(crate) fn forward_tasks<'a>(
        &'a mut self,
        inputs: usize,
        weights: &'a [&'a [f32]],
        biases: &'a [&'a [f32]],
        out: &'a mut [f32],
        keep: Keep,
    ) -> Vec<MemberTask<'a, E>> {
        let ctx = Ctx {
            dims: &self.shape.dims,
            pd: &self.pd,
            pb: self.pb,
            batch: self.shape.batch,
            kernel: self.kernel,
            layer_norm: self.shape.layer_norm,
        };
        let n_out = *ctx.dims.last().unwrap();
        let shared = &self.inputs;
        self.members
            .iter_mut()
            .zip(out.chunks_mut(ctx.batch * n_out))
            .enumerate()
            .map(|(m, (member, y))| -> MemberTask<'a, E> {
                Box::new(move |s: &mut Scratch<E>| {
                    let input = &shared[m % inputs];
                    member_forward(&ctx, m, member, input, s, weights, biases, y, keep)
                })
            })
            .collect()
    }

    /// The backward pass of the last forward pass, for the output gradient `d_out`
    /// `(members, batch, dims[L+1])`: the input's gradient into `grad_x` (shaped like the input;
    /// an input read by several members gets the sum of their gradients) and the parameters' gradients into `grads`,
    /// each only where asked for and kept by the forward pass.
    pub fn backward(
        &mut self,
        d_out: &[f32],
        grad_x: Option<&mut [f32]>,
        grads: Option<ParamGrads<'_>>,
    ) -> Result<(), MlpError> {
        let saved = self.check_backward(d_out, grad_x.as_deref(), grads.as_ref())?;
        match self.kernel.simd() {
            // SAFETY (both): the kernel token guarantees the level's features (see `Kernel`)
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { self.backward_avx512(d_out, grad_x, grads, saved) },
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => unsafe { self.backward_avx2(d_out, grad_x, grads, saved) },
            _ => self.backward_loops(d_out, grad_x, grads, saved),
        }
        Ok(())
    }

    /// The shapes of a backward pass's arguments, and what the forward pass kept for it.
    pub(crate) fn check_backward(
        &self,
        d_out: &[f32],
        grad_x: Option<&[f32]>,
        grads: Option<&ParamGrads<'_>>,
    ) -> Result<Saved, MlpError> {
        let saved = self.saved.ok_or(MlpError::NothingSaved)?;
        let s = &self.shape;
        let layers = s.dims.len() - 1;
        Self::check_len("d_out", d_out.len(), s.members * s.batch * s.dims[layers])?;
        if let Some(gx) = grad_x {
            if !saved.input_grad {
                return Err(MlpError::Shape(
                    "grad_x: the forward pass did not keep what the input's gradient needs".into(),
                ));
            }
            Self::check_len("grad_x", gx.len(), saved.inputs * s.batch * s.dims[0])?;
        }
        if let Some(g) = grads {
            if !saved.param_grad {
                return Err(MlpError::Shape(
                    "grads: the forward pass did not keep what the parameters' gradients need"
                        .into(),
                ));
            }
            if g.weights.len() != layers || g.biases.len() != layers {
                return Err(MlpError::Shape(format!("grads: expected {layers} layers")));
            }
            for l in 0..layers {
                Self::check_len(
                    &format!("grad weights[{l}]"),
                    g.weights[l].len(),
                    s.members * s.weight_len(l),
                )?;
                Self::check_len(
                    &format!("grad biases[{l}]"),
                    g.biases[l].len(),
                    s.members * s.dims[l + 1],
                )?;
            }
        }
        Ok(saved)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn backward_avx2(
        &mut self,
        d_out: &[f32],
        grad_x: Option<&mut [f32]>,
        grads: Option<ParamGrads<'_>>,
        saved: Saved,
    ) {
        self.backward_loops(d_out, grad_x, grads, saved)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq")]
    unsafe fn backward_avx512(
        &mut self,
        d_out: &[f32],
        grad_x: Option<&mut [f32]>,
        grads: Option<ParamGrads<'_>>,
        saved: Saved,
    ) {
        self.backward_loops(d_out, grad_x, grads, saved)
    }

    /// The loops of [`Workspace::backward`] (checked arguments), inlined into copies compiled
    /// for AVX-512 and for AVX2: the members spread over the threads, then the input's
    /// gradient summed over the members reading it, in member order.
    #[inline(always)]
    fn backward_loops(
        &mut self,
        d_out: &[f32],
        grad_x: Option<&mut [f32]>,
        grads: Option<ParamGrads<'_>>,
        saved: Saved,
    ) {
        let mut scratch = std::mem::take(&mut self.scratch);
        let threads = self.threads.clone();
        let tasks = self.backward_tasks(d_out, grad_x.is_some(), grads, saved);
        run_tasks(&threads, &mut scratch, tasks);
        self.scratch = scratch;
        if let Some(gx) = grad_x {
            self.sum_input_grad(gx, saved);
        }
    }

    /// The members' shares of a backward pass (checked arguments, see
    /// [`Workspace::check_backward`]), one task per member, to run on any threads (see
    /// [`run_tasks`]); with `want_dx`, [`Workspace::sum_input_grad`] after them.
    pub(crate) fn backward_tasks<'a>(
        &'a mut self,
        d_out: &'a [f32],
        want_dx: bool,
        grads: Option<ParamGrads<'a>>,
        saved: Saved,
    ) -> Vec<MemberTask<'a, E>> {
        let ctx = Ctx {
            dims: &self.shape.dims,
            pd: &self.pd,
            pb: self.pb,
            batch: self.shape.batch,
            kernel: self.kernel,
            layer_norm: self.shape.layer_norm,
        };
        let (members, batch, dims) = (self.shape.members, ctx.batch, ctx.dims);
        let layers = dims.len() - 1;
        // each member's share of the gradients' arrays
        let mut member_grads: Vec<Option<ParamGrads<'a>>> = (0..members).map(|_| None).collect();
        if let Some(g) = grads {
            let mut w: Vec<_> = (g.weights.into_iter().enumerate())
                .map(|(l, a)| a.chunks_mut(dims[l] * dims[l + 1]))
                .collect();
            let mut b: Vec<_> = (g.biases.into_iter().enumerate())
                .map(|(l, a)| a.chunks_mut(dims[l + 1]))
                .collect();
            for mg in member_grads.iter_mut() {
                *mg = Some(ParamGrads {
                    weights: w.iter_mut().map(|c| c.next().unwrap()).collect(),
                    biases: b.iter_mut().map(|c| c.next().unwrap()).collect(),
                });
            }
        }
        debug_assert!(member_grads
            .iter()
            .all(|g| g.as_ref().is_none_or(|g| g.weights.len() == layers)));
        let n_out = dims[layers];
        let shared = &self.inputs;
        self.members
            .iter_mut()
            .zip(d_out.chunks(batch * n_out))
            .zip(member_grads)
            .enumerate()
            .map(|(m, ((member, dy), g))| -> MemberTask<'a, E> {
                Box::new(move |s: &mut Scratch<E>| {
                    let input = &shared[m % saved.inputs];
                    member_backward(&ctx, member, input, s, dy, g, want_dx)
                })
            })
            .collect()
    }

    /// The input's gradient of the last backward pass into `gx` (shaped like the input): the
    /// members' gradients summed per input, in member order.
    #[inline(always)]
    pub(crate) fn sum_input_grad(&self, gx: &mut [f32], saved: Saved) {
        let (batch, n_in, pd0) = (self.shape.batch, self.shape.dims[0], self.pd[0]);
        gx.fill(0.0);
        for (m, member) in self.members.iter().enumerate() {
            let src = m % saved.inputs;
            let gxm = &mut gx[src * batch * n_in..(src + 1) * batch * n_in];
            for b in 0..batch {
                for (g, &v) in gxm[b * n_in..(b + 1) * n_in]
                    .iter_mut()
                    .zip(&member.dx[b * pd0..b * pd0 + n_in])
                {
                    *g += v;
                }
            }
        }
    }

    /// Scratch for `threads` threads running tasks of any of `shapes`' passes.
    pub(crate) fn scratch_for(shapes: &[&MlpShape], threads: usize) -> Vec<Scratch<E>> {
        let (mut pb, mut widest, mut out_len) = (0, 0, 0);
        for s in shapes {
            let l_out = s.hidden_layers();
            pb = pb.max(round_up(s.batch));
            widest = widest.max(s.dims[..=l_out].iter().map(|&d| round_up(d)).max().unwrap());
            out_len = out_len.max(s.weight_len(l_out));
        }
        (0..threads)
            .map(|_| Scratch::new(pb, widest, out_len))
            .collect()
    }
}

/// One member's share of a pass (see [`Workspace::forward_tasks`]), run by whichever thread
/// with that thread's scratch.
pub(crate) type MemberTask<'a, E> = Box<dyn FnOnce(&mut Scratch<E>) + Send + 'a>;

/// `tasks` spread over `threads` (contiguous runs, one per thread), each thread with its own
/// `scratch` (at least one per thread, each large enough for every task).
pub(crate) fn run_tasks<E: Operand>(
    threads: &Threads,
    scratch: &mut [Scratch<E>],
    tasks: Vec<MemberTask<'_, E>>,
) {
    threads.run(tasks, scratch, |task, s| task(s));
}

/// One member's forward pass on the simd level of `ctx.kernel` (a copy of the loops compiled
/// for it), whichever thread runs it.
#[allow(clippy::too_many_arguments)]
fn member_forward<E: Operand>(
    ctx: &Ctx<'_>,
    m: usize,
    member: &mut MemberBufs<E>,
    input: &InputBufs<E>,
    s: &mut Scratch<E>,
    weights: &[&[f32]],
    biases: &[&[f32]],
    y: &mut [f32],
    keep: Keep,
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn avx512<E: Operand>(
        ctx: &Ctx<'_>,
        m: usize,
        member: &mut MemberBufs<E>,
        input: &InputBufs<E>,
        s: &mut Scratch<E>,
        weights: &[&[f32]],
        biases: &[&[f32]],
        y: &mut [f32],
        keep: Keep,
    ) {
        member_forward_loops(ctx, m, member, input, s, weights, biases, y, keep, true)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn avx2<E: Operand>(
        ctx: &Ctx<'_>,
        m: usize,
        member: &mut MemberBufs<E>,
        input: &InputBufs<E>,
        s: &mut Scratch<E>,
        weights: &[&[f32]],
        biases: &[&[f32]],
        y: &mut [f32],
        keep: Keep,
    ) {
        member_forward_loops(ctx, m, member, input, s, weights, biases, y, keep, false)
    }
    match ctx.kernel.simd() {
        // SAFETY (both): the kernel token guarantees the level's features (see `Kernel`)
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => unsafe { avx512(ctx, m, member, input, s, weights, biases, y, keep) },
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => unsafe { avx2(ctx, m, member, input, s, weights, biases, y, keep) },
        _ => member_forward_loops(ctx, m, member, input, s, weights, biases, y, keep, false),
    }
}

/// Member `m`'s layers: each hidden layer one product and one pass for the bias, the
/// normalisation (if any) and the ReLU, keeping what the backward pass needs; then the
/// float32 output layer into `y` `(batch, dims[L+1])`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn member_forward_loops<E: Operand>(
    ctx: &Ctx<'_>,
    m: usize,
    member: &mut MemberBufs<E>,
    input: &InputBufs<E>,
    s: &mut Scratch<E>,
    weights: &[&[f32]],
    biases: &[&[f32]],
    y: &mut [f32],
    keep: Keep,
    avx512: bool,
) {
    let (dims, pd, pb, batch) = (ctx.dims, ctx.pd, ctx.pb, ctx.batch);
    let l_out = dims.len() - 2;
    for l in 0..l_out {
        let (n_in, n_o) = (dims[l], dims[l + 1]);
        let (p_in, p_o) = (pd[l], pd[l + 1]);
        let w = &weights[l][m * n_in * n_o..(m + 1) * n_in * n_o];
        let b = &biases[l][m * n_o..(m + 1) * n_o];
        pair_rows_f32::<E>(&mut s.w_pairs, w, n_in, n_o, p_in, p_o);
        let (below, above) = member.rows.split_at_mut(l + 1);
        let a: &[E] = if l == 0 { &input.rows } else { &below[l] };
        gemm(
            ctx.kernel,
            &mut s.c,
            a,
            p_in,
            E::unpair(&s.w_pairs),
            pb,
            p_o,
            p_in,
        );
        let next = &mut above[0];
        if ctx.layer_norm {
            let (xhat, inv_std) = (&mut member.xhat[l], &mut member.inv_std[l]);
            bias_norm_relu_rows(next, xhat, inv_std, &s.c, b, pb, p_o, n_o);
        } else {
            bias_relu_rows(next, &s.c, b, pb, p_o, n_o);
        }
        if keep.param_grad && l + 1 < l_out {
            transposed_rows(
                &mut member.cols[l + 1],
                &mut s.x_pairs,
                next,
                pb,
                p_o,
                avx512,
            );
        }
        if keep.input_grad || (keep.param_grad && l > 0) {
            // W^T paired over its rows is W's rows of operands, as pairs, transposed
            to_operand_rows(E::unpair_mut(&mut s.w_rows), w, n_in, n_o, p_o);
            let wt = &mut member.wt_pairs[l];
            E::transpose_pairs(wt, p_in, &s.w_rows, p_o / 2, p_in, p_o / 2, avx512);
        }
    }
    // the output layer in float32 on the widened last activations
    let (n_in, n_o) = (dims[l_out], dims[l_out + 1]);
    let w = &weights[l_out][m * n_in * n_o..(m + 1) * n_in * n_o];
    let b = &biases[l_out][m * n_o..(m + 1) * n_o];
    transpose_f32(&mut member.w_out, w, n_in, n_o);
    let h = &member.rows[l_out];
    output_layer(y, h, pd[l_out], &member.w_out, b, batch, n_in, n_o);
}

/// One member's backward pass on the simd level of `ctx.kernel`, as [`member_forward`].
fn member_backward<E: Operand>(
    ctx: &Ctx<'_>,
    member: &mut MemberBufs<E>,
    input: &InputBufs<E>,
    s: &mut Scratch<E>,
    dy: &[f32],
    grads: Option<ParamGrads<'_>>,
    want_dx: bool,
) {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq")]
    unsafe fn avx512<E: Operand>(
        ctx: &Ctx<'_>,
        member: &mut MemberBufs<E>,
        input: &InputBufs<E>,
        s: &mut Scratch<E>,
        dy: &[f32],
        grads: Option<ParamGrads<'_>>,
        want_dx: bool,
    ) {
        member_backward_loops(ctx, member, input, s, dy, grads, want_dx)
    }
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn avx2<E: Operand>(
        ctx: &Ctx<'_>,
        member: &mut MemberBufs<E>,
        input: &InputBufs<E>,
        s: &mut Scratch<E>,
        dy: &[f32],
        grads: Option<ParamGrads<'_>>,
        want_dx: bool,
    ) {
        member_backward_loops(ctx, member, input, s, dy, grads, want_dx)
    }
    match ctx.kernel.simd() {
        // SAFETY (both): the kernel token guarantees the level's features (see `Kernel`)
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => unsafe { avx512(ctx, member, input, s, dy, grads, want_dx) },
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2 => unsafe { avx2(ctx, member, input, s, dy, grads, want_dx) },
        _ => member_backward_loops(ctx, member, input, s, dy, grads, want_dx),
    }
}

/// One member's layers backwards from its output gradient `dy` `(batch, dims[L+1])`: its
/// parameters' gradients into `grads` (its share of the arrays) and, with `want_dx`, its
/// input's gradient into `member.dx`.
#[inline(always)]
fn member_backward_loops<E: Operand>(
    ctx: &Ctx<'_>,
    member: &mut MemberBufs<E>,
    input: &InputBufs<E>,
    s: &mut Scratch<E>,
    dy: &[f32],
    mut grads: Option<ParamGrads<'_>>,
    want_dx: bool,
) {
    let (dims, pd, pb, batch) = (ctx.dims, ctx.pd, ctx.pb, ctx.batch);
    let l_out = dims.len() - 2;
    let (n_in, n_o) = (dims[l_out], dims[l_out + 1]);
    let h = &member.rows[l_out];
    if let Some(g) = grads.as_mut() {
        let (gw, gb) = (&mut *g.weights[l_out], &mut *g.biases[l_out]);
        output_layer_param_grads(gw, gb, &mut s.g, h, pd[l_out], dy, batch, n_in, n_o);
    }
    // the gradient of the last activations, (pb, pd[L]), zero beyond the batch
    output_layer_input_grad(&mut s.c, dy, &member.w_out, batch, pb, n_in, n_o, pd[l_out]);
    for l in (0..l_out).rev() {
        let (n_in, n_o) = (dims[l], dims[l + 1]);
        let (p_in, p_o) = (pd[l], pd[l + 1]);
        let bias_grad = grads.as_mut().map(|g| &mut *g.biases[l]);
        // dz = dh * relu'(z) (through the normalisation, if any) as rows of operands, the bias
        // gradient summed in float32
        let h_next = if ctx.layer_norm {
            norm_relu_grad::<E>(
                &mut s.c,
                &member.xhat[l],
                &member.inv_std[l],
                pb,
                p_o,
                batch,
                n_o,
            );
            None
        } else {
            Some(member.rows[l + 1].as_slice())
        };
        relu_grad(&mut s.dz_rows, &s.c, h_next, pb, p_o, batch, n_o, bias_grad);
        if let Some(g) = grads.as_mut() {
            // dW (p_in, p_o) = x^T (p_in, pb) . dz (pb, p_o), dz paired over the batch
            pair_rows(&mut s.dz_pairs, &s.dz_rows, p_o, pb, p_o);
            let cols = if l == 0 { &input.cols } else { &member.cols[l] };
            let dz = E::unpair(&s.dz_pairs);
            gemm(ctx.kernel, &mut s.g, E::unpair(cols), pb, dz, p_in, p_o, pb);
            let gw = &mut *g.weights[l];
            for i in 0..n_in {
                gw[i * n_o..(i + 1) * n_o].copy_from_slice(&s.g[i * p_o..i * p_o + n_o]);
            }
        }
        if l > 0 || want_dx {
            // dh of the layer below (pb, p_in) = dz (pb, p_o) . W^T
            let wt = E::unpair(&member.wt_pairs[l]);
            gemm(
                ctx.kernel,
                &mut s.c_next,
                &s.dz_rows,
                p_o,
                wt,
                pb,
                p_in,
                p_o,
            );
            std::mem::swap(&mut s.c, &mut s.c_next);
        }
    }
    if want_dx {
        let len = pb * pd[0];
        member.dx[..len].copy_from_slice(&s.c[..len]);
    }
}

/// `x (batch, n)` float32 -> rows of operands `(pb, pn)`, zero-padded.
#[inline(always)]
fn to_operand_rows<E: Operand>(dst: &mut [E], x: &[f32], batch: usize, n: usize, pn: usize) {
    dst.fill(E::default());
    for b in 0..batch {
        for (d, &v) in dst[b * pn..b * pn + n]
            .iter_mut()
            .zip(&x[b * n..(b + 1) * n])
        {
            *d = E::from_f32(v);
        }
    }
}

/// `cols (pn, pb)` = the operands' `rows (pb, pn)` transposed: the rows paired (into
/// `scratch`), then transposed as pairs, each pair being two consecutive rows' entries.
#[inline(always)]
fn transposed_rows<E: Operand>(
    cols: &mut [E::Pair],
    scratch: &mut [E::Pair],
    rows: &[E],
    pb: usize,
    pn: usize,
    avx512: bool,
) {
    pair_rows(scratch, rows, pn, pb, pn);
    E::transpose_pairs(cols, pb / 2, scratch, pn, pb / 2, pn, avx512);
}

/// `dst = relu(c + bias)` rounded to the operands over `(pb, pn)`; columns beyond `n` stay zero.
#[inline(always)]
fn bias_relu_rows<E: Operand>(
    dst: &mut [E],
    c: &[f32],
    bias: &[f32],
    pb: usize,
    pn: usize,
    n: usize,
) {
    for b in 0..pb {
        let row = &c[b * pn..b * pn + n];
        let out = &mut dst[b * pn..(b + 1) * pn];
        for ((d, &v), &bi) in out[..n].iter_mut().zip(row).zip(bias) {
            *d = E::from_f32((v + bi).max(0.0));
        }
        out[n..].fill(E::default());
    }
}

/// With layer normalisation: `xhat = (c + bias - mean) / sqrt(var + 1e-5)` over each row's `n`
/// units, `dst = relu(xhat)` rounded to the operands; `xhat` and each row's `1 / std` are kept
/// for the backward pass. Columns beyond `n` stay zero.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn bias_norm_relu_rows<E: Operand>(
    dst: &mut [E],
    xhat: &mut [f32],
    inv_std: &mut [f32],
    c: &[f32],
    bias: &[f32],
    pb: usize,
    pn: usize,
    n: usize,
) {
    for b in 0..pb {
        let z = &mut xhat[b * pn..(b + 1) * pn];
        for ((z, &v), &bi) in z[..n].iter_mut().zip(&c[b * pn..b * pn + n]).zip(bias) {
            *z = v + bi;
        }
        let mean = sum16(&z[..n]) / n as f32;
        for z in z[..n].iter_mut() {
            *z -= mean;
        }
        let var = sum_sq16(&z[..n]) / n as f32;
        let inv = 1.0 / (var + 1e-5).sqrt();
        inv_std[b] = inv;
        let out = &mut dst[b * pn..(b + 1) * pn];
        for (d, z) in out[..n].iter_mut().zip(z[..n].iter_mut()) {
            *z *= inv;
            *d = E::from_f32(z.max(0.0));
        }
        z[n..].fill(0.0);
        out[n..].fill(E::default());
    }
}

/// The backward pass of `relu(layer_norm(z))` in place on `dh (pb, pn)`:
/// `dxhat = dh * (xhat > 0)`, `dz = (dxhat - mean(dxhat) - xhat mean(dxhat xhat)) / std`
/// over each row's `n` units; rows beyond the batch and columns beyond `n` become zero.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn norm_relu_grad<E: Operand>(
    dh: &mut [f32],
    xhat: &[f32],
    inv_std: &[f32],
    pb: usize,
    pn: usize,
    batch: usize,
    n: usize,
) {
    for b in 0..pb {
        let d = &mut dh[b * pn..(b + 1) * pn];
        if b >= batch {
            d.fill(0.0);
            continue;
        }
        let x = &xhat[b * pn..b * pn + n];
        for (g, &xv) in d[..n].iter_mut().zip(x) {
            // relu' on the activation as an operand: positive exactly where xhat rounds above
            // zero
            if E::from_f32(xv.max(0.0)) == E::default() {
                *g = 0.0;
            }
        }
        let mean_g = sum16(&d[..n]) / n as f32;
        let mean_gx = dot16(&d[..n], x) / n as f32;
        let inv = inv_std[b];
        for (g, &xv) in d[..n].iter_mut().zip(x) {
            *g = (*g - mean_g - xv * mean_gx) * inv;
        }
        d[n..].fill(0.0);
    }
}

/// Sums in 16 lanes (vectorised).
#[inline(always)]
fn sum16(x: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let chunks = x.len() / 16;
    for c in 0..chunks {
        for k in 0..16 {
            acc[k] += x[c * 16 + k];
        }
    }
    acc.iter().sum::<f32>() + x[chunks * 16..].iter().sum::<f32>()
}

#[inline(always)]
fn sum_sq16(x: &[f32]) -> f32 {
    dot16(x, x)
}

#[inline(always)]
fn dot16(x: &[f32], y: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let chunks = x.len() / 16;
    for c in 0..chunks {
        for k in 0..16 {
            acc[k] += x[c * 16 + k] * y[c * 16 + k];
        }
    }
    acc.iter().sum::<f32>()
        + x[chunks * 16..]
            .iter()
            .zip(&y[chunks * 16..])
            .map(|(a, b)| a * b)
            .sum::<f32>()
}

/// `w (n_in, n_o)` transposed into `wt (n_o, n_in)`.
#[inline(always)]
fn transpose_f32(wt: &mut [f32], w: &[f32], n_in: usize, n_o: usize) {
    for i in 0..n_in {
        for o in 0..n_o {
            wt[o * n_in + i] = w[i * n_o + o];
        }
    }
}

/// `sum_i widen(h[i]) * w[i]`, in 16 lanes (a float sum is only vectorised when written so).
#[inline(always)]
fn dot_widened<E: Operand>(h: &[E], w: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let chunks = h.len() / 16;
    for c in 0..chunks {
        let (hc, wc) = (&h[c * 16..c * 16 + 16], &w[c * 16..c * 16 + 16]);
        for k in 0..16 {
            acc[k] += hc[k].to_f32() * wc[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for k in chunks * 16..h.len() {
        s += h[k].to_f32() * w[k];
    }
    s
}

/// `y (batch, n_o) = widen(h) (batch, n_in) · w + bias`, float32, from `wt = w^T (n_o, n_in)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn output_layer<E: Operand>(
    y: &mut [f32],
    h: &[E],
    ph: usize,
    wt: &[f32],
    bias: &[f32],
    batch: usize,
    n_in: usize,
    n_o: usize,
) {
    for b in 0..batch {
        let hb = &h[b * ph..b * ph + n_in];
        for o in 0..n_o {
            y[b * n_o + o] = bias[o] + dot_widened(hb, &wt[o * n_in..(o + 1) * n_in]);
        }
    }
}

/// The output layer's weight `h^T dy` and bias `sum_b dy` gradients, float32; `scratch` holds
/// the weights' gradient transposed `(n_o, n_in)` while it is summed.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn output_layer_param_grads<E: Operand>(
    gw: &mut [f32],
    gb: &mut [f32],
    scratch: &mut [f32],
    h: &[E],
    ph: usize,
    dy: &[f32],
    batch: usize,
    n_in: usize,
    n_o: usize,
) {
    let gwt = &mut scratch[..n_o * n_in];
    gwt.fill(0.0);
    gb.fill(0.0);
    for b in 0..batch {
        let hb = &h[b * ph..b * ph + n_in];
        for o in 0..n_o {
            let d = dy[b * n_o + o];
            gb[o] += d;
            for (g, &hv) in gwt[o * n_in..(o + 1) * n_in].iter_mut().zip(hb) {
                *g += hv.to_f32() * d;
            }
        }
    }
    transpose_f32(gw, gwt, n_o, n_in);
}

/// `dh (pb, ph) = dy (batch, n_o) · w^T` from `wt = w^T (n_o, n_in)`, zero beyond the batch
/// and beyond `n_in`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn output_layer_input_grad(
    dh: &mut [f32],
    dy: &[f32],
    wt: &[f32],
    batch: usize,
    pb: usize,
    n_in: usize,
    n_o: usize,
    ph: usize,
) {
    dh[..pb * ph].fill(0.0);
    for b in 0..batch {
        let row = &mut dh[b * ph..b * ph + n_in];
        for o in 0..n_o {
            let d = dy[b * n_o + o];
            for (r, &w) in row.iter_mut().zip(&wt[o * n_in..(o + 1) * n_in]) {
                *r += d * w;
            }
        }
    }
}

/// The ReLU's backward: `dh *= (h > 0)` in place over `(pb, pn)` (rows beyond the batch are
/// zero), the result as rows of operands into `dz`, and its column sums (the bias gradient,
/// float32) into `bias_grad` when given.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn relu_grad<E: Operand>(
    dz: &mut [E],
    dh: &[f32],
    h: Option<&[E]>,
    pb: usize,
    pn: usize,
    batch: usize,
    n: usize,
    bias_grad: Option<&mut [f32]>,
) {
    let mut bias_grad = bias_grad;
    if let Some(g) = bias_grad.as_deref_mut() {
        g.fill(0.0);
    }
    for b in 0..pb {
        let out = &mut dz[b * pn..(b + 1) * pn];
        if b >= batch {
            out.fill(E::default());
            continue;
        }
        let d = &dh[b * pn..(b + 1) * pn];
        let Some(h) = h else {
            // the gradient is final already (normalised layers: `norm_relu_grad`)
            for (o, &g) in out.iter_mut().zip(d) {
                *o = E::from_f32(g);
            }
            if let Some(gb) = bias_grad.as_deref_mut() {
                for (s, &g) in gb.iter_mut().zip(&d[..n]) {
                    *s += g;
                }
            }
            continue;
        };
        let hb = &h[b * pn..(b + 1) * pn];
        // h is a ReLU output: the gradient passes where it is positive
        for ((o, &g), &hv) in out.iter_mut().zip(d).zip(hb) {
            *o = E::from_f32(if hv.is_positive() { g } else { 0.0 });
        }
        if let Some(gb) = bias_grad.as_deref_mut() {
            for ((s, &g), &hv) in gb.iter_mut().zip(&d[..n]).zip(&hb[..n]) {
                *s += if hv.is_positive() { g } else { 0.0 };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gemm::Product;

    #[test]
    fn the_input_is_padded_to_the_kernels_granule_and_hidden_widths_to_the_tile() {
        let critics = MlpShape::new(6, 256, vec![33, 128, 100, 1]).unwrap();
        assert_eq!(
            padded_dims::<u16>(&critics, Kernel::PORTABLE),
            [48, 128, 128]
        );
        // SAFETY: the token is only asked for its granule, never run
        let avx512 = unsafe { Kernel::new_unchecked(Product::Fma, Simd::Avx512) };
        assert_eq!(padded_dims::<u16>(&critics, avx512), [64, 128, 128]);
        let actors = MlpShape::new(3, 256, vec![10, 128, 128, 2]).unwrap();
        assert_eq!(
            padded_dims::<u16>(&actors, Kernel::PORTABLE),
            [16, 128, 128]
        );
    }
}
