//! One gradient step of (multi-agent) soft actor-critic on the fused passes, in one call.
//!
//! The step is masac's MASAC update (with one agent: SAC), line by line what
//! `masac.agents.MASAC` computes with torch, so that a step costs the networks' passes and a
//! few element-wise loops instead of hundreds of small torch operations:
//!
//! 1. **critics** (soft Bellman residual): the policies' next actions and log-probabilities,
//!    the target critics on the next state, `y = r + discount * (min(Q'_1, Q'_2) - alpha logp')`,
//!    the critics on the stored actions, loss `sum 0.5 (Q - y)^2 / batch`, one Adam step;
//! 2. **actors**: fresh actions, every agent's critics (just updated) on the joint action in
//!    which only its own action carries a gradient, loss `sum (alpha logp - min(Q_1, Q_2)) /
//!    batch` (a tie splits the gradient, as torch's `minimum` does), one Adam step;
//! 3. **temperatures** (when tuned): gradient `-(mean logp + target entropy)`, one Adam step;
//! 4. **targets**: Polyak averaging `target += tau (critic - target)`.
//!
//! Policies are tanh-squashed Gaussians: the actor's output layer gives the mean (plus a fixed
//! linear prior of the input, when there is one) and `pre`, with
//! `log_std = tanh(pre) * 3.5 - 1.5` (in `[-5, 2]`), `u = mean + std * noise`, `a = tanh(u)`,
//! `log pi = sum(-log_std - noise^2 / 2 - log(2 pi) / 2 - 2 (log 2 - u - softplus(-2u)))`.
//!
//! Adam is torch's (no weight decay, no AMSGrad): `m = b1 m + (1 - b1) g`,
//! `v = b2 v + (1 - b2) g^2`, `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`,
//! its states those of `torch.optim.Adam`, so that checkpoints read the same either way.
//!
//! Layouts (row-major float32): `inputs (2, batch, agents, obs)` (the current and the next
//! state's network inputs), `action (batch, agents * act)`, `reward (batch, agents)`,
//! `discount (batch)`, `noise (2, agents, batch, act)` (the next and the current state's
//! policy noise); parameters in torch's order, `[W_0, b_0, W_1, b_1, ...]`.

#![allow(clippy::needless_range_loop)] // the loops index several arrays of one layout alike

use std::time::Instant;

use crate::gemm::Kernel;
use crate::mlp::{run_tasks, Keep, MlpError, MlpShape, ParamGrads, Scratch, Threads, Workspace};
use crate::operand::Operand;

const LOG_STD_MID: f32 = -1.5;
const LOG_STD_HALF_RANGE: f32 = 3.5;
const LOG2: f32 = std::f32::consts::LN_2;
const HALF_LOG_2PI: f32 = 0.918_938_5;

/// The sizes of the learner.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SacShape {
    pub agents: usize,
    /// one agent's network input and action widths
    pub obs: usize,
    pub act: usize,
    pub batch: usize,
    pub actor_hidden: Vec<usize>,
    pub critic_hidden: Vec<usize>,
    /// the critics' hidden layers normalised (see [`MlpShape::layer_norm`])
    pub critic_layer_norm: bool,
}

impl SacShape {
    fn actor_dims(&self) -> Vec<usize> {
        let mut d = vec![self.obs];
        d.extend(&self.actor_hidden);
        d.push(2 * self.act);
        d
    }
    fn critic_dims(&self) -> Vec<usize> {
        let mut d = vec![self.agents * (self.obs + self.act)];
        d.extend(&self.critic_hidden);
        d.push(1);
        d
    }
}

/// Adam's settings and the step's other constants.
#[derive(Clone, Copy, Debug)]
pub struct Hyper {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub tau: f32,
    pub target_entropy: f32,
    pub autotune_alpha: bool,
}

/// One optimiser's state per parameter: first and second moments and the step count.
pub struct AdamSlots<'a> {
    pub exp_avg: Vec<&'a mut [f32]>,
    pub exp_avg_sq: Vec<&'a mut [f32]>,
    pub step: Vec<&'a mut [f32]>,
}

/// Everything a step reads and updates.
pub struct Params<'a> {
    pub actor: Vec<&'a mut [f32]>,
    pub critic: Vec<&'a mut [f32]>,
    pub target: Vec<&'a mut [f32]>,
    /// `(agents)`
    pub log_alpha: &'a mut [f32],
    pub actor_adam: AdamSlots<'a>,
    pub critic_adam: AdamSlots<'a>,
    pub alpha_adam: AdamSlots<'a>,
}

/// One batch (see the module's documentation for the layouts).
pub struct Batch<'a> {
    pub inputs: &'a [f32],
    pub action: &'a [f32],
    pub reward: &'a [f32],
    pub discount: &'a [f32],
    pub noise: &'a [f32],
}

/// What a step reports: both losses, the mean of the critics' values on the stored actions
/// and the mean temperature (before the step's update).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Stats {
    pub critic_loss: f64,
    pub actor_loss: f64,
    pub q_mean: f64,
    pub alpha_mean: f64,
}

/// Where the steps so far spent their time, in seconds (summed over steps).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimes {
    /// the networks' forward and backward passes
    pub passes: f64,
    /// the three Adam steps
    pub adam: f64,
    /// the target critics' averaging
    pub polyak: f64,
    /// the whole steps (the element-wise work between the passes is the rest)
    pub total: f64,
    pub steps: u64,
}

/// The buffers of the steps of one learner, its networks' products on operands `E` (`u16`:
/// bfloat16, the default; `f32`: float32; see [`crate::operand`]).
pub struct SacUpdate<E: Operand = u16> {
    shape: SacShape,
    kernel: Kernel,
    threads: Threads,
    times: StepTimes,
    /// the actors' fixed linear prior `(agents, obs, act)`, if any
    prior: Option<Vec<f32>>,
    /// the actors at the current state (kept for their backward pass) and at the next
    actor_ws: Workspace<E>,
    actor_next_ws: Workspace<E>,
    /// the critics on the stored actions, the target critics on the next state's
    critic_shared_ws: Workspace<E>,
    target_ws: Workspace<E>,
    critic_agents_ws: Workspace<E>,
    /// one per thread, for the passes of several networks run at once
    scratch: Vec<Scratch<E>>,
    actor_grads: Vec<Vec<f32>>,
    critic_grads: Vec<Vec<f32>>,
    // scratch
    cur: PolicyBufs,
    next: PolicyBufs,
    q_next: Vec<f32>,
    xa: Vec<f32>,
    xa_agents: Vec<f32>,
    q: Vec<f32>,
    y: Vec<f32>,
    dq: Vec<f32>,
    dxa: Vec<f32>,
    dhead: Vec<f32>,
}

/// One evaluation of the policies: the agents' inputs `s (agents, batch, obs)`, the actors'
/// outputs `head (agents, batch, 2 act)`, the actions `act_out (agents, batch, act)`, their
/// log-probabilities `logp (agents, batch)`, and what the backward pass needs (`std`, `tpre`).
struct PolicyBufs {
    s: Vec<f32>,
    head: Vec<f32>,
    act_out: Vec<f32>,
    logp: Vec<f32>,
    std: Vec<f32>,
    tpre: Vec<f32>,
}

impl PolicyBufs {
    fn new(n: usize, b: usize, obs: usize, act: usize) -> PolicyBufs {
        PolicyBufs {
            s: vec![0.0; n * b * obs],
            head: vec![0.0; n * b * 2 * act],
            act_out: vec![0.0; n * b * act],
            logp: vec![0.0; n * b],
            std: vec![0.0; n * b * act],
            tpre: vec![0.0; n * b * act],
        }
    }
}

fn lens(dims: &[usize], members: usize) -> Vec<usize> {
    (0..dims.len() - 1)
        .flat_map(|l| [members * dims[l] * dims[l + 1], members * dims[l + 1]])
        .collect()
}

fn check(what: &str, got: &[&mut [f32]], want: &[usize]) -> Result<(), MlpError> {
    if got.len() != want.len() {
        return Err(MlpError::Shape(format!(
            "{what}: expected {} tensors, got {}",
            want.len(),
            got.len()
        )));
    }
    for (k, (g, &w)) in got.iter().zip(want).enumerate() {
        if g.len() != w {
            return Err(MlpError::Shape(format!(
                "{what}[{k}]: expected {w} values, got {}",
                g.len()
            )));
        }
    }
    Ok(())
}

fn check_slots(what: &str, slots: &AdamSlots<'_>, want: &[usize]) -> Result<(), MlpError> {
    check(&format!("{what}.exp_avg"), &slots.exp_avg, want)?;
    check(&format!("{what}.exp_avg_sq"), &slots.exp_avg_sq, want)?;
    check(&format!("{what}.step"), &slots.step, &vec![1; want.len()])
}

#[inline(always)]
fn split_params<'p>(params: &'p [&mut [f32]]) -> (Vec<&'p [f32]>, Vec<&'p [f32]>) {
    let w = params.iter().step_by(2).map(|p| &**p).collect();
    let b = params.iter().skip(1).step_by(2).map(|p| &**p).collect();
    (w, b)
}

/// One network's backward pass from its output gradient `d_out` into `grads`, then the Adam
/// step of its parameters (both clocked).
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn descend<E: Operand>(
    ws: &mut Workspace<E>,
    d_out: &[f32],
    grads: &mut [Vec<f32>],
    params: &mut [&mut [f32]],
    slots: &mut AdamSlots<'_>,
    h: &Hyper,
    threads: &Threads,
    times: &mut StepTimes,
) -> Result<(), MlpError> {
    let t = Instant::now();
    let (weights, biases) = split_grads(grads);
    ws.backward(d_out, None, Some(ParamGrads { weights, biases }))?;
    times.passes += t.elapsed().as_secs_f64();
    let t = Instant::now();
    adam(params, grads, slots, h, threads);
    times.adam += t.elapsed().as_secs_f64();
    Ok(())
}

/// The elements per piece of work of the element-wise loops spread over threads.
const CHUNK: usize = 8192;

/// torch's Adam step on every parameter of one optimiser, the elements in pieces spread over
/// `threads` (each element's arithmetic is the same on any thread).
#[inline(always)]
fn adam(
    params: &mut [&mut [f32]],
    grads: &[Vec<f32>],
    slots: &mut AdamSlots<'_>,
    h: &Hyper,
    threads: &Threads,
) {
    let mut pieces = Vec::new();
    let tensors = params
        .iter_mut()
        .zip(grads)
        .zip(slots.exp_avg.iter_mut())
        .zip(slots.exp_avg_sq.iter_mut())
        .zip(slots.step.iter_mut());
    for ((((p, g), m), v), step) in tensors {
        let scales = adam_scales(&mut step[0], h);
        let chunks = p
            .chunks_mut(CHUNK)
            .zip(g.chunks(CHUNK))
            .zip(m.chunks_mut(CHUNK))
            .zip(v.chunks_mut(CHUNK));
        for (((p, g), m), v) in chunks {
            pieces.push((p, g, m, v, scales));
        }
    }
    let mut none = vec![(); threads.count()];
    threads.run(pieces, &mut none, |(p, g, m, v, scales), _| {
        adam_elements(p, g, m, v, scales, h)
    });
}

/// One more Adam step counted in `step`: the step size `lr / (1 - b1^t)` and `sqrt(1 - b2^t)`.
#[inline(always)]
fn adam_scales(step: &mut f32, h: &Hyper) -> (f32, f32) {
    *step += 1.0;
    let t = *step as f64;
    let step_size = (h.lr / (1.0 - h.beta1.powf(t))) as f32;
    let bc2_sqrt = (1.0 - h.beta2.powf(t)).sqrt() as f32;
    (step_size, bc2_sqrt)
}

#[inline(always)]
fn adam_elements(
    p: &mut [f32],
    g: &[f32],
    m: &mut [f32],
    v: &mut [f32],
    (step_size, bc2_sqrt): (f32, f32),
    h: &Hyper,
) {
    let (b1, b2, eps) = (h.beta1 as f32, h.beta2 as f32, h.eps as f32);
    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        *m = b1 * *m + (1.0 - b1) * g;
        *v = b2 * *v + (1.0 - b2) * g * g;
        *p -= step_size * *m / (v.sqrt() / bc2_sqrt + eps);
    }
}

#[inline(always)]
fn softplus(x: f32) -> f32 {
    // torch's softplus (beta 1, threshold 20)
    if x > 20.0 {
        x
    } else {
        x.exp().ln_1p()
    }
}

impl SacUpdate {
    /// Buffers for `shape` (`prior`: `(agents, obs, act)`), the products on bfloat16 operands,
    /// computing with `kernel`.
    pub fn new(
        shape: SacShape,
        prior: Option<Vec<f32>>,
        kernel: Kernel,
    ) -> Result<SacUpdate, MlpError> {
        SacUpdate::with_operands(shape, prior, kernel)
    }
}

impl<E: Operand> SacUpdate<E> {
    /// Buffers for `shape` (`prior`: `(agents, obs, act)`), the products on operands `E`
    /// (`SacUpdate::<f32>::with_operands` for float32), computing with `kernel`, or for
    /// float32 with its vector level's FMA kernel ([`Operand::kernel_for`]).
    pub fn with_operands(
        shape: SacShape,
        prior: Option<Vec<f32>>,
        kernel: Kernel,
    ) -> Result<SacUpdate<E>, MlpError> {
        let kernel = E::kernel_for(kernel);
        let (n, b) = (shape.agents, shape.batch);
        if n == 0 || shape.obs == 0 || shape.act == 0 {
            return Err(MlpError::Shape(
                "agents, obs and act must be positive".into(),
            ));
        }
        if let Some(p) = &prior {
            if p.len() != n * shape.obs * shape.act {
                return Err(MlpError::Shape(format!(
                    "prior: expected {} values, got {}",
                    n * shape.obs * shape.act,
                    p.len()
                )));
            }
        }
        let ad = shape.actor_dims();
        let cd = shape.critic_dims();
        let actor_shape = MlpShape::new(n, b, ad.clone())?;
        let critic_shape =
            MlpShape::new(2 * n, b, cd.clone())?.with_layer_norm(shape.critic_layer_norm);
        let scratch = Workspace::<E>::scratch_for(&[&actor_shape, &critic_shape], 1);
        let (obs, act, cin) = (shape.obs, shape.act, cd[0]);
        Ok(SacUpdate {
            kernel,
            threads: Threads::default(),
            times: StepTimes::default(),
            prior,
            actor_ws: Workspace::with_operands(actor_shape.clone(), kernel),
            actor_next_ws: Workspace::with_operands(actor_shape, kernel),
            critic_shared_ws: Workspace::with_operands(critic_shape.clone(), kernel),
            target_ws: Workspace::with_operands(critic_shape.clone(), kernel),
            critic_agents_ws: Workspace::with_operands(critic_shape, kernel),
            scratch,
            actor_grads: lens(&ad, n).into_iter().map(|l| vec![0.0; l]).collect(),
            critic_grads: lens(&cd, 2 * n).into_iter().map(|l| vec![0.0; l]).collect(),
            cur: PolicyBufs::new(n, b, obs, act),
            next: PolicyBufs::new(n, b, obs, act),
            q_next: vec![0.0; 2 * n * b],
            xa: vec![0.0; b * cin],
            xa_agents: vec![0.0; n * b * cin],
            q: vec![0.0; 2 * n * b],
            y: vec![0.0; n * b],
            dq: vec![0.0; 2 * n * b],
            dxa: vec![0.0; n * b * cin],
            dhead: vec![0.0; n * b * 2 * act],
            shape,
        })
    }

    /// The sizes these buffers are for.
    pub fn shape(&self) -> &SacShape {
        &self.shape
    }

    /// (agents, obs, act, batch)
    fn sizes(&self) -> (usize, usize, usize, usize) {
        let s = &self.shape;
        (s.agents, s.obs, s.act, s.batch)
    }

    /// The kernel the passes run on.
    pub fn kernel(&self) -> Kernel {
        self.kernel
    }

    /// `"bf16"` or `"fp32"`: the products' operands.
    pub fn operands(&self) -> &'static str {
        E::NAME
    }

    /// Spreads the networks' members (every agent's actor, every agent's twin critics) over
    /// `threads` threads from now on (the caller's and helpers of this update's own); the
    /// results do not change (see [`Threads`]). The actors at both states and the critics on
    /// the stored actions are one piece of work (the actors' parameters change last), so that
    /// three actors and six critics fill two threads evenly.
    pub fn set_threads(&mut self, threads: usize) -> Result<(), MlpError> {
        let threads = Threads::new(threads)?;
        for ws in [
            &mut self.actor_ws,
            &mut self.actor_next_ws,
            &mut self.critic_shared_ws,
            &mut self.target_ws,
            &mut self.critic_agents_ws,
        ] {
            ws.set_threads(threads.clone());
        }
        let shapes = [self.actor_ws.shape(), self.critic_shared_ws.shape()];
        self.scratch = Workspace::<E>::scratch_for(&shapes, threads.count());
        self.threads = threads;
        Ok(())
    }

    /// How many threads the passes and the element-wise loops of Adam and the Polyak
    /// averaging run on.
    pub fn threads(&self) -> usize {
        self.threads.count()
    }

    /// Where the steps so far spent their time.
    pub fn times(&self) -> StepTimes {
        self.times
    }

    /// The agents' inputs at state `which` (0 current, 1 next) into `pol.s (agents, batch,
    /// obs)`, from `(batch, agents, obs)`.
    #[inline(always)]
    fn agent_inputs(
        sizes: (usize, usize, usize, usize),
        batch: &Batch<'_>,
        which: usize,
        pol: &mut PolicyBufs,
    ) {
        let (n, obs, _, b) = sizes;
        let x = &batch.inputs[which * b * n * obs..(which + 1) * b * n * obs];
        for i in 0..n {
            for r in 0..b {
                pol.s[(i * b + r) * obs..(i * b + r + 1) * obs]
                    .copy_from_slice(&x[(r * n + i) * obs..(r * n + i + 1) * obs]);
            }
        }
    }

    /// The policies' squashed Gaussians from the actors' outputs `pol.head` with noise
    /// `noise[noise_at]`: actions into `pol.act_out`, log-probabilities into `pol.logp`, what
    /// the backward pass needs into `pol.std`, `pol.tpre`.
    #[inline(always)]
    fn squash(
        sizes: (usize, usize, usize, usize),
        prior: Option<&[f32]>,
        batch: &Batch<'_>,
        noise_at: usize,
        pol: &mut PolicyBufs,
    ) {
        let (n, obs, act, b) = sizes;
        let noise = &batch.noise[noise_at * n * b * act..(noise_at + 1) * n * b * act];
        for i in 0..n {
            for r in 0..b {
                let row = i * b + r;
                let h = &pol.head[row * 2 * act..(row + 1) * 2 * act];
                let mut neg_logp = 0.0f32;
                for j in 0..act {
                    let mut mean = h[j];
                    if let Some(prior) = prior {
                        let s = &pol.s[row * obs..(row + 1) * obs];
                        mean += (0..obs)
                            .map(|o| s[o] * prior[(i * obs + o) * act + j])
                            .sum::<f32>();
                    }
                    let tpre = h[act + j].tanh();
                    let log_std = tpre * LOG_STD_HALF_RANGE + LOG_STD_MID;
                    let std = log_std.exp();
                    let e = noise[row * act + j];
                    let u = mean + std * e;
                    let a = u.tanh();
                    neg_logp += log_std + 2.0 * (LOG2 - u - softplus(-2.0 * u)) + 0.5 * e * e;
                    pol.act_out[row * act + j] = a;
                    pol.std[row * act + j] = std;
                    pol.tpre[row * act + j] = tpre;
                }
                pol.logp[row] = -neg_logp - act as f32 * HALF_LOG_2PI;
            }
        }
    }

    /// The critics' input rows `[x | joint action]` for the state `which`, the joint action
    /// being the stored `(batch, agents * act)` rows or, with `policy`, those actions
    /// `(agents, batch, act)`.
    #[inline(always)]
    fn critic_input(
        sizes: (usize, usize, usize, usize),
        batch: &Batch<'_>,
        which: usize,
        policy: Option<&[f32]>,
        xa: &mut [f32],
    ) {
        let (n, obs, act, b) = sizes;
        let (jo, ja) = (n * obs, n * act);
        let x = &batch.inputs[which * b * jo..(which + 1) * b * jo];
        for r in 0..b {
            let row = &mut xa[r * (jo + ja)..(r + 1) * (jo + ja)];
            row[..jo].copy_from_slice(&x[r * jo..(r + 1) * jo]);
            if let Some(act_out) = policy {
                for i in 0..n {
                    row[jo + i * act..jo + (i + 1) * act]
                        .copy_from_slice(&act_out[(i * b + r) * act..(i * b + r + 1) * act]);
                }
            } else {
                row[jo..].copy_from_slice(&batch.action[r * ja..(r + 1) * ja]);
            }
        }
    }

    /// One gradient step (see the module's documentation); updates `params` in place.
    pub fn step(
        &mut self,
        p: &mut Params<'_>,
        batch: &Batch<'_>,
        h: &Hyper,
    ) -> Result<Stats, MlpError> {
        match self.kernel.simd() {
            // SAFETY (both): the kernel token guarantees the level's features (see `Kernel`)
            #[cfg(target_arch = "x86_64")]
            crate::gemm::Simd::Avx512 => unsafe { self.step_avx512(p, batch, h) },
            #[cfg(target_arch = "x86_64")]
            crate::gemm::Simd::Avx2 => unsafe { self.step_avx2(p, batch, h) },
            _ => self.step_loops(p, batch, h),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn step_avx2(
        &mut self,
        p: &mut Params<'_>,
        batch: &Batch<'_>,
        h: &Hyper,
    ) -> Result<Stats, MlpError> {
        self.step_loops(p, batch, h)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq")]
    unsafe fn step_avx512(
        &mut self,
        p: &mut Params<'_>,
        batch: &Batch<'_>,
        h: &Hyper,
    ) -> Result<Stats, MlpError> {
        self.step_loops(p, batch, h)
    }

    /// The loops of [`SacUpdate::step`], inlined into copies compiled for AVX-512 and for AVX2
    /// (the same arithmetic: no sum is reordered, no product fused).
    #[inline(always)]
    fn step_loops(
        &mut self,
        p: &mut Params<'_>,
        batch: &Batch<'_>,
        h: &Hyper,
    ) -> Result<Stats, MlpError> {
        let (n, obs, act, b) = self.sizes();
        let (ad, cd) = (self.shape.actor_dims(), self.shape.critic_dims());
        let (al, cl) = (lens(&ad, n), lens(&cd, 2 * n));
        check("actor", &p.actor, &al)?;
        check("critic", &p.critic, &cl)?;
        check("target", &p.target, &cl)?;
        check_slots("actor_adam", &p.actor_adam, &al)?;
        check_slots("critic_adam", &p.critic_adam, &cl)?;
        if p.log_alpha.len() != n {
            return Err(MlpError::Shape(format!(
                "log_alpha: expected {n} values, got {}",
                p.log_alpha.len()
            )));
        }
        check_slots("alpha_adam", &p.alpha_adam, &[n])?;
        let want = [
            ("inputs", batch.inputs.len(), 2 * b * n * obs),
            ("action", batch.action.len(), b * n * act),
            ("reward", batch.reward.len(), b * n),
            ("discount", batch.discount.len(), b),
            ("noise", batch.noise.len(), 2 * n * b * act),
        ];
        for (what, got, w) in want {
            if got != w {
                return Err(MlpError::Shape(format!(
                    "{what}: expected {w} values, got {got}"
                )));
            }
        }
        let t_step = Instant::now();
        let alpha: Vec<f32> = p.log_alpha.iter().map(|v| v.exp()).collect();
        let inv_b = 1.0 / b as f32;

        // the actors at the next state and at the current one (the same parameters: the
        // actors change last) and the critics on the stored actions, all in one piece of work
        // for the threads
        let sizes = self.sizes();
        Self::agent_inputs(sizes, batch, 1, &mut self.next);
        Self::agent_inputs(sizes, batch, 0, &mut self.cur);
        Self::critic_input(sizes, batch, 0, None, &mut self.xa);
        let (aw, ab) = split_params(&p.actor);
        let (cw, cb) = split_params(&p.critic);
        let keep_params = Keep {
            param_grad: true,
            input_grad: false,
        };
        self.actor_next_ws
            .check_forward(&self.next.s, n, &aw, &ab, &self.next.head)?;
        self.actor_ws
            .check_forward(&self.cur.s, n, &aw, &ab, &self.cur.head)?;
        self.critic_shared_ws
            .check_forward(&self.xa, 1, &cw, &cb, &self.q)?;
        let t_pass = Instant::now();
        let s0 = &mut self.scratch[0];
        self.actor_next_ws
            .prepare_forward(&self.next.s, n, Keep::NOTHING, s0);
        self.actor_ws
            .prepare_forward(&self.cur.s, n, keep_params, s0);
        self.critic_shared_ws
            .prepare_forward(&self.xa, 1, keep_params, s0);
        let next =
            (self.actor_next_ws).forward_tasks(n, &aw, &ab, &mut self.next.head, Keep::NOTHING);
        let cur = (self.actor_ws).forward_tasks(n, &aw, &ab, &mut self.cur.head, keep_params);
        let mut critics =
            (self.critic_shared_ws).forward_tasks(1, &cw, &cb, &mut self.q, keep_params);
        // in halves of equal work: one actor and one critic each
        let second = critics.split_off(critics.len() / 2);
        let tasks = next
            .into_iter()
            .chain(critics)
            .chain(cur)
            .chain(second)
            .collect();
        run_tasks(&self.threads, &mut self.scratch, tasks);
        self.times.passes += t_pass.elapsed().as_secs_f64();
        let prior = self.prior.as_deref();
        Self::squash(sizes, prior, batch, 0, &mut self.next); // the next state's noise first
        Self::squash(sizes, prior, batch, 1, &mut self.cur);

        // 1. critics: y = r + discount (min Q'(s', a') - alpha logp(a'|s'))
        Self::critic_input(sizes, batch, 1, Some(&self.next.act_out), &mut self.xa);
        let (tw, tb) = split_params(&p.target);
        let t_pass = Instant::now();
        self.target_ws
            .forward(&self.xa, 1, &tw, &tb, &mut self.q_next, Keep::NOTHING)?;
        self.times.passes += t_pass.elapsed().as_secs_f64();
        for i in 0..n {
            for r in 0..b {
                let soft = self.q_next[i * b + r].min(self.q_next[(n + i) * b + r])
                    - alpha[i] * self.next.logp[i * b + r];
                self.y[i * b + r] = batch.reward[r * n + i] + batch.discount[r] * soft;
            }
        }
        let (mut critic_loss, mut q_sum) = (0.0f64, 0.0f64);
        for c in 0..2 * n {
            for r in 0..b {
                let d = self.q[c * b + r] - self.y[(c % n) * b + r];
                critic_loss += 0.5 * (d as f64) * (d as f64);
                q_sum += self.q[c * b + r] as f64;
                self.dq[c * b + r] = d * inv_b;
            }
        }
        critic_loss /= b as f64;
        descend(
            &mut self.critic_shared_ws,
            &self.dq,
            &mut self.critic_grads,
            &mut p.critic,
            &mut p.critic_adam,
            h,
            &self.threads,
            &mut self.times,
        )?;

        // 2. actors: each agent's critics on the joint fresh action, its own action differentiated
        Self::critic_input(sizes, batch, 0, Some(&self.cur.act_out), &mut self.xa);
        let cin = cd[0];
        for i in 0..n {
            self.xa_agents[i * b * cin..(i + 1) * b * cin].copy_from_slice(&self.xa);
        }
        let (cw, cb) = split_params(&p.critic);
        let t_pass = Instant::now();
        self.critic_agents_ws.forward(
            &self.xa_agents,
            n,
            &cw,
            &cb,
            &mut self.q,
            Keep {
                param_grad: false,
                input_grad: true,
            },
        )?;
        self.times.passes += t_pass.elapsed().as_secs_f64();
        let mut actor_loss = 0.0f64;
        for i in 0..n {
            for r in 0..b {
                let (q1, q2) = (self.q[i * b + r], self.q[(n + i) * b + r]);
                actor_loss += (alpha[i] * self.cur.logp[i * b + r] - q1.min(q2)) as f64;
                let (g1, g2) = if q1 < q2 {
                    (-inv_b, 0.0)
                } else if q1 > q2 {
                    (0.0, -inv_b)
                } else {
                    (-0.5 * inv_b, -0.5 * inv_b)
                };
                self.dq[i * b + r] = g1;
                self.dq[(n + i) * b + r] = g2;
            }
        }
        actor_loss /= b as f64;
        let t_pass = Instant::now();
        self.critic_agents_ws
            .backward(&self.dq, Some(&mut self.dxa), None)?;
        self.times.passes += t_pass.elapsed().as_secs_f64();
        let jo = n * obs;
        let noise = &batch.noise[n * b * act..]; // the current state's
        for i in 0..n {
            let dlogp = alpha[i] * inv_b;
            for r in 0..b {
                let row = i * b + r;
                for j in 0..act {
                    let k = row * act + j;
                    let da = self.dxa[(i * b + r) * cin + jo + i * act + j];
                    let a = self.cur.act_out[k];
                    let du = da * (1.0 - a * a) + dlogp * 2.0 * a;
                    let dlog_std = du * self.cur.std[k] * noise[k] - dlogp;
                    let tpre = self.cur.tpre[k];
                    self.dhead[row * 2 * act + j] = du;
                    self.dhead[row * 2 * act + act + j] =
                        dlog_std * LOG_STD_HALF_RANGE * (1.0 - tpre * tpre);
                }
            }
        }
        descend(
            &mut self.actor_ws,
            &self.dhead,
            &mut self.actor_grads,
            &mut p.actor,
            &mut p.actor_adam,
            h,
            &self.threads,
            &mut self.times,
        )?;

        // 3. temperatures
        let alpha_mean = alpha.iter().map(|&a| a as f64).sum::<f64>() / n as f64;
        if h.autotune_alpha {
            let g: Vec<f32> = (0..n)
                .map(|i| {
                    -(self.cur.logp[i * b..(i + 1) * b].iter().sum::<f32>() * inv_b
                        + h.target_entropy)
                })
                .collect();
            let scales = adam_scales(&mut p.alpha_adam.step[0][0], h);
            let (m, v) = (
                &mut *p.alpha_adam.exp_avg[0],
                &mut *p.alpha_adam.exp_avg_sq[0],
            );
            adam_elements(p.log_alpha, &g, m, v, scales, h);
        }

        // 4. target critics
        let t_polyak = Instant::now();
        let mut pieces = Vec::new();
        for (t, c) in p.target.iter_mut().zip(p.critic.iter()) {
            pieces.extend(t.chunks_mut(CHUNK).zip(c.chunks(CHUNK)));
        }
        let mut none = vec![(); self.threads.count()];
        self.threads.run(pieces, &mut none, |(t, c), _| {
            for (t, &c) in t.iter_mut().zip(c) {
                *t += h.tau * (c - *t);
            }
        });
        self.times.polyak += t_polyak.elapsed().as_secs_f64();
        self.times.steps += 1;
        self.times.total += t_step.elapsed().as_secs_f64();
        Ok(Stats {
            critic_loss,
            actor_loss,
            q_mean: q_sum / (2 * n * b) as f64,
            alpha_mean,
        })
    }
}

#[inline(always)]
fn split_grads(g: &mut [Vec<f32>]) -> (Vec<&mut [f32]>, Vec<&mut [f32]>) {
    let mut w = Vec::new();
    let mut b = Vec::new();
    for (k, v) in g.iter_mut().enumerate() {
        if k % 2 == 0 {
            w.push(v.as_mut_slice());
        } else {
            b.push(v.as_mut_slice());
        }
    }
    (w, b)
}
