//! Forward and backward passes of an ensemble of ReLU MLPs, each member with its own weights.
//!
//! Member `m` maps an input row `x` (`dims[0]` wide) through hidden layers
//! `h_{l+1} = relu(h_l W_l[m] + b_l[m])` and an output layer `y = h_L W_L[m] + b_L[m]`
//! (`dims[L+1]` wide, no activation). The hidden layers' products take bfloat16 operands (the
//! input, the activations, the weights rounded to bfloat16) with float32 sums; biases, ReLUs and
//! the output layer are float32 (the output layer reads the bfloat16 activations, widened). The
//! backward pass rounds each layer's gradient to bfloat16 for its two products and keeps the
//! bias gradients float32. This is the arithmetic of torch's bfloat16 matrix products without
//! the intermediate roundings of the sums.
//!
//! A [`Workspace`] holds what the backward pass needs from the forward pass (the activations,
//! transposed for the weights' gradients, and the weights packed for the products), so that
//! one forward pass that keeps them is followed by any number of backward calls.
//!
//! Array layouts, all row-major float32: inputs `(inputs, batch, dims[0])`, `inputs` a divisor
//! of `members`, member `m` reading input `m % inputs` (one input can feed every member, or
//! each agent's input both of its critics), weights of layer `l` `(members, dims[l], dims[l+1])`, biases
//! `(members, dims[l+1])`, outputs `(members, batch, dims[L+1])`.

use crate::bf16;
use crate::gemm::{gemm, Kernel, TILE};
use crate::layout::{as_u16, as_u16_mut, pair_rows, pair_rows_f32, transpose_u32};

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

    /// Hidden layers (the layers computed with bfloat16 products).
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

/// Buffers of one ensemble MLP's passes at one shape (allocated once, reused by every call).
pub struct Workspace {
    shape: MlpShape,
    kernel: Kernel,
    /// batch and widths `dims[0..=L]` rounded up to the tile size
    pb: usize,
    pd: Vec<usize>,
    /// per member and layer `l in 0..=L`: the bfloat16 input rows of layer `l` `(pb, pd[l])`
    rows: Vec<Vec<u16>>,
    /// per member and hidden layer `l`: its input transposed `(pd[l], pb)` (bfloat16, stored
    /// as words), for the weights' gradient
    cols: Vec<Vec<u32>>,
    /// per member and hidden layer `l`: `W_l^T` paired `(pd[l+1] / 2, pd[l])`, for the input's
    /// gradient
    wt_pairs: Vec<Vec<u32>>,
    /// the output layer's weights transposed `(members, dims[L+1], dims[L])`, as the forward
    /// pass saw them
    w_out: Vec<f32>,
    /// scratch
    w_pairs: Vec<u32>,
    w_rows: Vec<u32>,
    x_pairs: Vec<u32>,
    c: Vec<f32>,
    c_next: Vec<f32>,
    dz_rows: Vec<u16>,
    dz_pairs: Vec<u32>,
    g: Vec<f32>,
    /// per member and hidden layer, with layer normalisation: the normalised pre-activations
    /// `(pb, pd[l+1])` and each row's `1 / std` `(pb)`
    xhat: Vec<Vec<f32>>,
    inv_std: Vec<Vec<f32>>,
    saved: Option<Saved>,
}

#[derive(Clone, Copy)]
struct Saved {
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
    /// Buffers for `shape`, computing with `kernel` ([`Kernel::detect`] for the fastest).
    pub fn new(shape: MlpShape, kernel: Kernel) -> Workspace {
        let l_out = shape.hidden_layers();
        let pb = round_up(shape.batch);
        let pd: Vec<usize> = shape.dims[..=l_out].iter().map(|&d| round_up(d)).collect();
        let members = shape.members;
        let widest = *pd.iter().max().unwrap();
        let (mut rows, mut cols, mut wt_pairs) = (Vec::new(), Vec::new(), Vec::new());
        for _ in 0..members {
            for &p in &pd {
                rows.push(vec![0u16; pb * p]);
            }
            for l in 0..l_out {
                cols.push(vec![0u32; pd[l] * pb / 2]);
                wt_pairs.push(vec![0u32; pd[l + 1] / 2 * pd[l]]);
            }
        }
        let out_len = shape.weight_len(l_out);
        Workspace {
            kernel,
            pb,
            rows,
            cols,
            wt_pairs,
            w_out: vec![0.0; members * out_len],
            w_pairs: vec![0; widest * widest / 2],
            w_rows: vec![0; widest * widest / 2],
            x_pairs: vec![0; pb * widest / 2],
            c: vec![0.0; pb * widest],
            c_next: vec![0.0; pb * widest],

            dz_rows: vec![0; pb * widest],
            dz_pairs: vec![0; pb * widest / 2],
            g: vec![0.0; (widest * widest).max(out_len)],
            xhat: if shape.layer_norm {
                (0..members * l_out)
                    .map(|k| vec![0.0; pb * pd[k % l_out + 1]])
                    .collect()
            } else {
                Vec::new()
            },
            inv_std: if shape.layer_norm {
                (0..members * l_out).map(|_| vec![0.0; pb]).collect()
            } else {
                Vec::new()
            },
            saved: None,
            pd,
            shape,
        }
    }

    /// The shape these buffers are for.
    pub fn shape(&self) -> &MlpShape {
        &self.shape
    }

    /// The kernel the products run on.
    pub fn kernel(&self) -> Kernel {
        self.kernel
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
        Self::check_len("out", out.len(), s.members * s.batch * s.dims[layers])?;
        #[cfg(target_arch = "x86_64")]
        if self.kernel == Kernel::Amx {
            // SAFETY: AMX implies AVX-512 (Kernel::detect checks both)
            unsafe { self.forward_avx512(x, inputs, weights, biases, out, keep) };
            return Ok(());
        }
        self.forward_loops(x, inputs, weights, biases, out, keep, false);
        Ok(())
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
        self.forward_loops(x, inputs, weights, biases, out, keep, true)
    }

    /// The loops of [`Workspace::forward`] (checked arguments), inlined into a copy compiled
    /// for AVX-512.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn forward_loops(
        &mut self,
        x: &[f32],
        inputs: usize,
        weights: &[&[f32]],
        biases: &[&[f32]],
        out: &mut [f32],
        keep: Keep,
        avx512: bool,
    ) {
        let (members, batch) = (self.shape.members, self.shape.batch);
        let dims = self.shape.dims.clone();
        let l_out = dims.len() - 2;
        let (pb, kernel) = (self.pb, self.kernel);
        let pd = self.pd.clone();
        self.saved = None;
        for m in 0..inputs {
            let xm = &x[m * batch * dims[0]..(m + 1) * batch * dims[0]];
            let rows0 = &mut self.rows[m * (l_out + 1)];
            to_bf16_rows(rows0, xm, batch, dims[0], pd[0]);
            if keep.param_grad {
                transposed_rows(
                    &mut self.cols[m * l_out],
                    &mut self.x_pairs,
                    rows0,
                    pb,
                    pd[0],
                    avx512,
                );
            }
        }
        for m in 0..members {
            let src = m % inputs;
            for l in 0..l_out {
                let (n_in, n_o) = (dims[l], dims[l + 1]);
                let w = &weights[l][m * n_in * n_o..(m + 1) * n_in * n_o];
                let b = &biases[l][m * n_o..(m + 1) * n_o];
                pair_rows_f32(&mut self.w_pairs, w, n_in, n_o, pd[l], pd[l + 1]);
                let a = if l == 0 {
                    &self.rows[src * (l_out + 1)]
                } else {
                    &self.rows[m * (l_out + 1) + l]
                };
                gemm(
                    kernel,
                    &mut self.c,
                    a,
                    pd[l],
                    as_u16(&self.w_pairs),
                    pb,
                    pd[l + 1],
                    pd[l],
                );
                let next = &mut self.rows[m * (l_out + 1) + l + 1];
                if self.shape.layer_norm {
                    let (xhat, inv_std) = (
                        &mut self.xhat[m * l_out + l],
                        &mut self.inv_std[m * l_out + l],
                    );
                    bias_norm_relu_to_bf16(next, xhat, inv_std, &self.c, b, pb, pd[l + 1], n_o);
                } else {
                    bias_relu_to_bf16(next, &self.c, b, pb, pd[l + 1], n_o);
                }
                if keep.param_grad && l + 1 < l_out {
                    let cols = &mut self.cols[m * l_out + l + 1];
                    transposed_rows(cols, &mut self.x_pairs, next, pb, pd[l + 1], avx512);
                }
                if keep.input_grad || (keep.param_grad && l > 0) {
                    // W^T paired over its rows is W's bfloat16 rows, as words, transposed
                    let (p_in, p_o) = (pd[l], pd[l + 1]);
                    to_bf16_rows(as_u16_mut(&mut self.w_rows), w, n_in, n_o, p_o);
                    let wt = &mut self.wt_pairs[m * l_out + l];
                    transpose_u32(wt, p_in, &self.w_rows, p_o / 2, p_in, p_o / 2, avx512);
                }
            }
            // the output layer in float32 on the widened last activations
            let (n_in, n_o) = (dims[l_out], dims[l_out + 1]);
            let w = &weights[l_out][m * n_in * n_o..(m + 1) * n_in * n_o];
            let b = &biases[l_out][m * n_o..(m + 1) * n_o];
            let h = &self.rows[m * (l_out + 1) + l_out];
            let y = &mut out[m * batch * n_o..(m + 1) * batch * n_o];
            let wt = &mut self.w_out[m * n_in * n_o..(m + 1) * n_in * n_o];
            transpose_f32(wt, w, n_in, n_o);
            output_layer(y, h, pd[l_out], wt, b, batch, n_in, n_o);
        }
        if keep.param_grad || keep.input_grad {
            self.saved = Some(Saved {
                inputs,
                param_grad: keep.param_grad,
                input_grad: keep.input_grad,
            });
        }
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
        let saved = self.saved.ok_or(MlpError::NothingSaved)?;
        let s = &self.shape;
        let layers = s.dims.len() - 1;
        Self::check_len("d_out", d_out.len(), s.members * s.batch * s.dims[layers])?;
        if let Some(gx) = grad_x.as_deref() {
            if !saved.input_grad {
                return Err(MlpError::Shape(
                    "grad_x: the forward pass did not keep what the input's gradient needs".into(),
                ));
            }
            Self::check_len("grad_x", gx.len(), saved.inputs * s.batch * s.dims[0])?;
        }
        if let Some(g) = grads.as_ref() {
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
        #[cfg(target_arch = "x86_64")]
        if self.kernel == Kernel::Amx {
            // SAFETY: AMX implies AVX-512 (Kernel::detect checks both)
            unsafe { self.backward_avx512(d_out, grad_x, grads, saved) };
            return Ok(());
        }
        self.backward_loops(d_out, grad_x, grads, saved);
        Ok(())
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

    /// The loops of [`Workspace::backward`] (checked arguments), inlined into a copy compiled
    /// for AVX-512.
    #[inline(always)]
    fn backward_loops(
        &mut self,
        d_out: &[f32],
        mut grad_x: Option<&mut [f32]>,
        mut grads: Option<ParamGrads<'_>>,
        saved: Saved,
    ) {
        let (members, batch) = (self.shape.members, self.shape.batch);
        let dims = self.shape.dims.clone();
        let l_out = dims.len() - 2;
        let (pb, kernel) = (self.pb, self.kernel);
        let pd = self.pd.clone();
        if let Some(gx) = grad_x.as_deref_mut() {
            gx.fill(0.0);
        }
        for m in 0..members {
            let src = m % saved.inputs;
            let (n_in, n_o) = (dims[l_out], dims[l_out + 1]);
            let dy = &d_out[m * batch * n_o..(m + 1) * batch * n_o];
            let h = &self.rows[m * (l_out + 1) + l_out];
            let wt = &self.w_out[m * n_in * n_o..(m + 1) * n_in * n_o];
            if let Some(g) = grads.as_mut() {
                output_layer_param_grads(
                    &mut g.weights[l_out][m * n_in * n_o..(m + 1) * n_in * n_o],
                    &mut g.biases[l_out][m * n_o..(m + 1) * n_o],
                    &mut self.g,
                    h,
                    pd[l_out],
                    dy,
                    batch,
                    n_in,
                    n_o,
                );
            }
            // the gradient of the last activations, (pb, pd[L]), zero beyond the batch
            output_layer_input_grad(&mut self.c, dy, wt, batch, pb, n_in, n_o, pd[l_out]);
            for l in (0..l_out).rev() {
                let (n_in, n_o) = (dims[l], dims[l + 1]);
                let (p_in, p_o) = (pd[l], pd[l + 1]);
                let h_next = &self.rows[m * (l_out + 1) + l + 1];
                let bias_grad = grads
                    .as_mut()
                    .map(|g| &mut g.biases[l][m * n_o..(m + 1) * n_o]);
                // dz = dh * relu'(z) (through the normalisation, if any) as bfloat16 rows, the
                // bias gradient summed in float32
                if self.shape.layer_norm {
                    norm_relu_grad(
                        &mut self.c,
                        &self.xhat[m * l_out + l],
                        &self.inv_std[m * l_out + l],
                        pb,
                        p_o,
                        batch,
                        n_o,
                    );
                }
                let h_next = if self.shape.layer_norm {
                    None
                } else {
                    Some(h_next.as_slice())
                };
                relu_grad(
                    &mut self.dz_rows,
                    &self.c,
                    h_next,
                    pb,
                    p_o,
                    batch,
                    n_o,
                    bias_grad,
                );
                if let Some(g) = grads.as_mut() {
                    // dW (p_in, p_o) = x^T (p_in, pb) . dz (pb, p_o), dz paired over the batch
                    pair_rows(&mut self.dz_pairs, &self.dz_rows, p_o, pb, p_o);
                    let cols = if l == 0 {
                        &self.cols[src * l_out]
                    } else {
                        &self.cols[m * l_out + l]
                    };
                    gemm(
                        kernel,
                        &mut self.g,
                        as_u16(cols),
                        pb,
                        as_u16(&self.dz_pairs),
                        p_in,
                        p_o,
                        pb,
                    );
                    let gw = &mut g.weights[l][m * n_in * n_o..(m + 1) * n_in * n_o];
                    for i in 0..n_in {
                        gw[i * n_o..(i + 1) * n_o].copy_from_slice(&self.g[i * p_o..i * p_o + n_o]);
                    }
                }
                if l > 0 || grad_x.is_some() {
                    // dh of the layer below (pb, p_in) = dz (pb, p_o) . W^T
                    let wt = as_u16(&self.wt_pairs[m * l_out + l]);
                    gemm(
                        kernel,
                        &mut self.c_next,
                        &self.dz_rows,
                        p_o,
                        wt,
                        pb,
                        p_in,
                        p_o,
                    );
                    std::mem::swap(&mut self.c, &mut self.c_next);
                }
            }
            if let Some(gx) = grad_x.as_deref_mut() {
                let n_in = dims[0];
                let gxm = &mut gx[src * batch * n_in..(src + 1) * batch * n_in];
                for b in 0..batch {
                    for (g, &v) in gxm[b * n_in..(b + 1) * n_in]
                        .iter_mut()
                        .zip(&self.c[b * pd[0]..b * pd[0] + n_in])
                    {
                        *g += v;
                    }
                }
            }
        }
    }
}

/// `x (batch, n)` float32 -> bfloat16 rows `(pb, pn)`, zero-padded.
#[inline(always)]
fn to_bf16_rows(dst: &mut [u16], x: &[f32], batch: usize, n: usize, pn: usize) {
    dst.fill(0);
    for b in 0..batch {
        for (d, &v) in dst[b * pn..b * pn + n]
            .iter_mut()
            .zip(&x[b * n..(b + 1) * n])
        {
            *d = bf16::from_f32(v);
        }
    }
}

/// `cols (pn, pb)` = the bfloat16 `rows (pb, pn)` transposed: the rows paired (into
/// `scratch`), then transposed as words, each word being two consecutive rows' entries.
#[inline(always)]
fn transposed_rows(
    cols: &mut [u32],
    scratch: &mut [u32],
    rows: &[u16],
    pb: usize,
    pn: usize,
    avx512: bool,
) {
    pair_rows(scratch, rows, pn, pb, pn);
    transpose_u32(cols, pb / 2, scratch, pn, pb / 2, pn, avx512);
}

/// `dst = bf16(relu(c + bias))` over `(pb, pn)`; columns beyond `n` stay zero.
#[inline(always)]
fn bias_relu_to_bf16(dst: &mut [u16], c: &[f32], bias: &[f32], pb: usize, pn: usize, n: usize) {
    for b in 0..pb {
        let row = &c[b * pn..b * pn + n];
        let out = &mut dst[b * pn..(b + 1) * pn];
        for ((d, &v), &bi) in out[..n].iter_mut().zip(row).zip(bias) {
            *d = bf16::from_f32((v + bi).max(0.0));
        }
        out[n..].fill(0);
    }
}

/// With layer normalisation: `xhat = (c + bias - mean) / sqrt(var + 1e-5)` over each row's `n`
/// units, `dst = bf16(relu(xhat))`; `xhat` and each row's `1 / std` are kept for the backward
/// pass. Columns beyond `n` stay zero.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn bias_norm_relu_to_bf16(
    dst: &mut [u16],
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
            *d = bf16::from_f32(z.max(0.0));
        }
        z[n..].fill(0.0);
        out[n..].fill(0);
    }
}

/// The backward pass of `relu(layer_norm(z))` in place on `dh (pb, pn)`:
/// `dxhat = dh * (xhat > 0)`, `dz = (dxhat - mean(dxhat) - xhat mean(dxhat xhat)) / std`
/// over each row's `n` units; rows beyond the batch and columns beyond `n` become zero.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn norm_relu_grad(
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
            // relu' on the bfloat16 activation: positive exactly where xhat rounds above zero
            if bf16::from_f32(xv.max(0.0)) == 0 {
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
fn dot_widened(h: &[u16], w: &[f32]) -> f32 {
    let mut acc = [0f32; 16];
    let chunks = h.len() / 16;
    for c in 0..chunks {
        let (hc, wc) = (&h[c * 16..c * 16 + 16], &w[c * 16..c * 16 + 16]);
        for k in 0..16 {
            acc[k] += bf16::to_f32(hc[k]) * wc[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for k in chunks * 16..h.len() {
        s += bf16::to_f32(h[k]) * w[k];
    }
    s
}

/// `y (batch, n_o) = widen(h) (batch, n_in) · w + bias`, float32, from `wt = w^T (n_o, n_in)`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn output_layer(
    y: &mut [f32],
    h: &[u16],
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
fn output_layer_param_grads(
    gw: &mut [f32],
    gb: &mut [f32],
    scratch: &mut [f32],
    h: &[u16],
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
                *g += bf16::to_f32(hv) * d;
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
/// zero), the result as bfloat16 rows into `dz`, and its column sums (the bias gradient,
/// float32) into `bias_grad` when given.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn relu_grad(
    dz: &mut [u16],
    dh: &[f32],
    h: Option<&[u16]>,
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
            out.fill(0);
            continue;
        }
        let d = &dh[b * pn..(b + 1) * pn];
        let Some(h) = h else {
            // the gradient is final already (normalised layers: `norm_relu_grad`)
            for (o, &g) in out.iter_mut().zip(d) {
                *o = bf16::from_f32(g);
            }
            if let Some(gb) = bias_grad.as_deref_mut() {
                for (s, &g) in gb.iter_mut().zip(&d[..n]) {
                    *s += g;
                }
            }
            continue;
        };
        let hb = &h[b * pn..(b + 1) * pn];
        // h is a ReLU output: positive bits (sign clear, nonzero) mean h > 0
        let active = |hv: u16| hv != 0 && hv & 0x8000 == 0;
        for ((o, &g), &hv) in out.iter_mut().zip(d).zip(hb) {
            *o = bf16::from_f32(if active(hv) { g } else { 0.0 });
        }
        if let Some(gb) = bias_grad.as_deref_mut() {
            for ((s, &g), &hv) in gb.iter_mut().zip(&d[..n]).zip(&hb[..n]) {
                *s += if active(hv) { g } else { 0.0 };
            }
        }
    }
}
