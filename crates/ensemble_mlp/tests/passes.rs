//! The fused passes against a plain float64 reference with the same roundings (bfloat16
//! operands, or float32 ones), on every kernel, at shapes that need padding and at the
//! learners' own.

use ensemble_mlp::{Keep, Kernel, MlpError, MlpShape, Operand, ParamGrads, Threads, Workspace};

/// A small deterministic generator (the tests need no statistical quality).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
    }
    fn vec(&mut self, n: usize, scale: f32) -> Vec<f32> {
        (0..n).map(|_| self.next() * scale).collect()
    }
}

struct Net {
    w: Vec<Vec<f32>>,
    b: Vec<Vec<f32>>,
}

fn net(shape: &MlpShape, rng: &mut Lcg) -> Net {
    let layers = shape.dims.len() - 1;
    let w = (0..layers)
        .map(|l| {
            rng.vec(
                shape.members * shape.weight_len(l),
                1.0 / (shape.dims[l] as f32).sqrt(),
            )
        })
        .collect();
    let b = (0..layers)
        .map(|l| rng.vec(shape.members * shape.dims[l + 1], 0.1))
        .collect();
    Net { w, b }
}

/// Output, input gradient, weight and bias gradients of one member.
type Reference = (Vec<f64>, Vec<f64>, Vec<Vec<f64>>, Vec<Vec<f64>>);

/// Forward and backward of member `m` in float64 with the fused passes' roundings: the
/// inputs, weights, activations and hidden-layer gradients rounded to the operands `E`.
fn reference<E: Operand>(
    shape: &MlpShape,
    net: &Net,
    x: &[f32],
    inputs: usize,
    dy: &[f32],
    m: usize,
) -> Reference {
    let (batch, dims) = (shape.batch, &shape.dims);
    let l_out = dims.len() - 2;
    let r = |v: f64| E::from_f32(v as f32).to_f32() as f64;
    let w = |l: usize, i: usize, o: usize| {
        net.w[l][m * dims[l] * dims[l + 1] + i * dims[l + 1] + o] as f64
    };
    let b = |l: usize, o: usize| net.b[l][m * dims[l + 1] + o] as f64;
    let xm = m % inputs;
    let mut hs: Vec<Vec<f64>> = vec![(0..batch * dims[0])
        .map(|i| r(x[xm * batch * dims[0] + i] as f64))
        .collect()];
    // with layer normalisation: each hidden layer's normalised pre-activations and 1 / std
    let mut xhats: Vec<Vec<f64>> = vec![];
    let mut invs: Vec<Vec<f64>> = vec![];
    for l in 0..l_out {
        let h = &hs[l];
        let no = dims[l + 1];
        let mut next = vec![0.0; batch * no];
        let (mut xhat, mut inv) = (vec![0.0; batch * no], vec![0.0; batch]);
        for bi in 0..batch {
            let z: Vec<f64> = (0..no)
                .map(|o| {
                    (0..dims[l])
                        .map(|i| h[bi * dims[l] + i] * r(w(l, i, o)))
                        .sum::<f64>()
                        + b(l, o)
                })
                .collect();
            let (mean, mut var) = (z.iter().sum::<f64>() / no as f64, 0.0);
            for v in &z {
                var += (v - mean) * (v - mean) / no as f64;
            }
            inv[bi] = 1.0 / (var + 1e-5).sqrt();
            for o in 0..no {
                let pre = if shape.layer_norm {
                    (z[o] - mean) * inv[bi]
                } else {
                    z[o]
                };
                xhat[bi * no + o] = pre;
                next[bi * no + o] = r(pre.max(0.0));
            }
        }
        hs.push(next);
        xhats.push(xhat);
        invs.push(inv);
    }
    let (n_in, n_o) = (dims[l_out], dims[l_out + 1]);
    let h = &hs[l_out];
    let y: Vec<f64> = (0..batch * n_o)
        .map(|k| {
            let (bi, o) = (k / n_o, k % n_o);
            (0..n_in)
                .map(|i| h[bi * n_in + i] * w(l_out, i, o))
                .sum::<f64>()
                + b(l_out, o)
        })
        .collect();
    let dym = &dy[m * batch * n_o..(m + 1) * batch * n_o];
    let mut gw = vec![vec![]; l_out + 1];
    let mut gb = vec![vec![]; l_out + 1];
    gw[l_out] = (0..n_in * n_o)
        .map(|k| {
            (0..batch)
                .map(|bi| h[bi * n_in + k / n_o] * dym[bi * n_o + k % n_o] as f64)
                .sum()
        })
        .collect();
    gb[l_out] = (0..n_o)
        .map(|o| (0..batch).map(|bi| dym[bi * n_o + o] as f64).sum())
        .collect();
    let mut dh: Vec<f64> = (0..batch * n_in)
        .map(|k| {
            (0..n_o)
                .map(|o| dym[(k / n_in) * n_o + o] as f64 * w(l_out, k % n_in, o))
                .sum()
        })
        .collect();
    for l in (0..l_out).rev() {
        let (ni, no) = (dims[l], dims[l + 1]);
        let mut dz: Vec<f64> = (0..batch * no)
            .map(|k| if hs[l + 1][k] > 0.0 { dh[k] } else { 0.0 })
            .collect();
        if shape.layer_norm {
            for bi in 0..batch {
                let (g, x) = (
                    &mut dz[bi * no..(bi + 1) * no],
                    &xhats[l][bi * no..(bi + 1) * no],
                );
                let mean_g = g.iter().sum::<f64>() / no as f64;
                let mean_gx = g.iter().zip(x).map(|(a, b)| a * b).sum::<f64>() / no as f64;
                for (gv, &xv) in g.iter_mut().zip(x) {
                    *gv = (*gv - mean_g - xv * mean_gx) * invs[l][bi];
                }
            }
        }
        gb[l] = (0..no)
            .map(|o| (0..batch).map(|bi| dz[bi * no + o]).sum())
            .collect();
        let dzr: Vec<f64> = dz.iter().map(|&v| r(v)).collect();
        gw[l] = (0..ni * no)
            .map(|k| {
                (0..batch)
                    .map(|bi| hs[l][bi * ni + k / no] * dzr[bi * no + k % no])
                    .sum()
            })
            .collect();
        dh = (0..batch * ni)
            .map(|k| {
                (0..no)
                    .map(|o| dzr[(k / ni) * no + o] * r(w(l, k % ni, o)))
                    .sum()
            })
            .collect();
    }
    (y, dh, gw, gb)
}

/// How far the passes may be from the reference, relative to the largest value: float32 sums
/// against float64 ones, and with bfloat16 operands a rare activation that rounds to the
/// neighbouring bfloat16 value (a relative change of 2^-8 of one term). Float32 operands are
/// held 20x tighter, closer than bfloat16 operands could come (their roundings alone move the
/// results by about 2^-9).
fn tolerance<E: Operand>() -> f64 {
    if E::NAME == "bf16" {
        2e-3
    } else {
        1e-4
    }
}

fn close_to(what: &str, got: &[f32], want: &[f64], tol: f64) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let scale = want.iter().fold(1e-6f64, |a, &v| a.max(v.abs()));
    for (k, (&g, &w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g as f64 - w).abs() <= tol * scale,
            "{what}[{k}]: {g} vs {w} (scale {scale})"
        );
    }
}

fn close(what: &str, got: &[f32], want: &[f64]) {
    close_to(what, got, want, tolerance::<u16>())
}

fn check_shape<E: Operand>(kernel: Kernel, shape: MlpShape, inputs: usize) {
    let (members, batch, dims) = (shape.members, shape.batch, shape.dims.clone());
    let dims = dims.as_slice();
    let mut rng = Lcg(members as u64 * 1000 + batch as u64 + dims[1] as u64);
    let net = net(&shape, &mut rng);
    let x = rng.vec(inputs * batch * dims[0], 1.0);
    let n_out = *dims.last().unwrap();
    let dy = rng.vec(members * batch * n_out, 1.0);
    let layers = dims.len() - 1;
    let mut ws = Workspace::<E>::with_operands(shape.clone(), kernel);
    let close = |what: &str, got: &[f32], want: &[f64]| close_to(what, got, want, tolerance::<E>());
    let mut y = vec![f32::NAN; members * batch * n_out];
    let w: Vec<&[f32]> = net.w.iter().map(|v| v.as_slice()).collect();
    let b: Vec<&[f32]> = net.b.iter().map(|v| v.as_slice()).collect();
    ws.forward(
        &x,
        inputs,
        &w,
        &b,
        &mut y,
        Keep {
            param_grad: true,
            input_grad: true,
        },
    )
    .unwrap();
    let mut gx = vec![f32::NAN; inputs * batch * dims[0]];
    let mut gw: Vec<Vec<f32>> = (0..layers)
        .map(|l| vec![f32::NAN; members * shape.weight_len(l)])
        .collect();
    let mut gb: Vec<Vec<f32>> = (0..layers)
        .map(|l| vec![f32::NAN; members * dims[l + 1]])
        .collect();
    {
        let grads = ParamGrads {
            weights: gw.iter_mut().map(|v| v.as_mut_slice()).collect(),
            biases: gb.iter_mut().map(|v| v.as_mut_slice()).collect(),
        };
        ws.backward(&dy, Some(&mut gx), Some(grads)).unwrap();
    }
    let mut gx_want = vec![0.0f64; gx.len()];
    for m in 0..members {
        let (yr, dxr, gwr, gbr) = reference::<E>(&shape, &net, &x, inputs, &dy, m);
        let ctx = format!(
            "{} operands on {kernel:?}, members {members} batch {batch} dims {dims:?} inputs {inputs} member {m}",
            E::NAME
        );
        close(
            &format!("{ctx} y"),
            &y[m * batch * n_out..(m + 1) * batch * n_out],
            &yr,
        );
        for l in 0..layers {
            let n = shape.weight_len(l);
            close(
                &format!("{ctx} grad w{l}"),
                &gw[l][m * n..(m + 1) * n],
                &gwr[l],
            );
            let n = dims[l + 1];
            close(
                &format!("{ctx} grad b{l}"),
                &gb[l][m * n..(m + 1) * n],
                &gbr[l],
            );
        }
        let xm = m % inputs;
        for (k, v) in dxr.iter().enumerate() {
            gx_want[xm * batch * dims[0] + k] += v;
        }
    }
    close(
        &format!("{} on {kernel:?} {dims:?} grad x", E::NAME),
        &gx,
        &gx_want,
    );
}

/// Every check of the passes against the reference, for operands `E` on every kernel.
fn check_all<E: Operand>(checks: impl Fn(Kernel, &dyn Fn(Kernel, MlpShape, usize))) {
    for kernel in kernels() {
        checks(kernel, &|k, shape, inputs| {
            check_shape::<E>(k, shape, inputs)
        });
    }
}

fn plain(members: usize, batch: usize, dims: &[usize]) -> MlpShape {
    MlpShape::new(members, batch, dims.to_vec()).unwrap()
}

/// Every kernel this CPU can run (the portable one everywhere); those it cannot are reported
/// as skipped.
fn kernels() -> Vec<Kernel> {
    let all = Kernel::available();
    for name in ["amx", "avx512-bf16", "avx512", "avx2"] {
        if let Err(e) = Kernel::by_name(name) {
            eprintln!("skipped the {name} kernel: {e}");
        }
    }
    all
}

fn padded_shapes(kernel: Kernel, check: &dyn Fn(Kernel, MlpShape, usize)) {
    check(kernel, plain(1, 5, &[3, 20, 2]), 1);
    check(kernel, plain(2, 37, &[33, 48, 40, 1]), 1);
    check(kernel, plain(4, 19, &[9, 32, 3]), 2); // two inputs, each read by two members
    check(kernel, plain(3, 33, &[10, 64, 64, 4]), 3);
}

fn learners_shapes(kernel: Kernel, check: &dyn Fn(Kernel, MlpShape, usize)) {
    check(kernel, plain(6, 256, &[33, 128, 128, 1]), 1); // twin critics of three agents
    check(kernel, plain(6, 256, &[33, 128, 128, 1]), 3); // ... on each agent's joint action
    check(kernel, plain(3, 256, &[10, 128, 128, 4]), 3); // three actors
}

fn layer_normalised_shapes(kernel: Kernel, check: &dyn Fn(Kernel, MlpShape, usize)) {
    let ln = |m, b, d: &[usize]| plain(m, b, d).with_layer_norm(true);
    check(kernel, ln(2, 37, &[33, 48, 40, 1]), 1);
    check(kernel, ln(6, 256, &[33, 128, 128, 1]), 3);
}

#[test]
fn passes_match_the_reference_at_padded_shapes() {
    check_all::<u16>(padded_shapes);
}

#[test]
fn passes_match_the_reference_at_the_learners_shapes() {
    check_all::<u16>(learners_shapes);
}

#[test]
fn layer_normalised_passes_match_the_reference() {
    check_all::<u16>(layer_normalised_shapes);
}

#[test]
fn float32_operands_match_the_float32_reference_at_padded_shapes() {
    check_all::<f32>(padded_shapes);
}

#[test]
fn float32_operands_match_the_float32_reference_at_the_learners_shapes() {
    check_all::<f32>(learners_shapes);
}

#[test]
fn float32_operands_match_the_reference_with_layer_normalisation() {
    check_all::<f32>(layer_normalised_shapes);
}

#[test]
fn float32_operands_are_closer_to_float32_than_bfloat16_operands_can_be() {
    // the tolerance of the float32 checks rejects the bfloat16 passes: against a reference
    // without roundings, bfloat16 operands miss by more
    let shape = plain(3, 256, &[10, 128, 128, 4]);
    let fails = std::panic::catch_unwind(|| {
        let (members, batch, dims) = (shape.members, shape.batch, shape.dims.clone());
        let mut rng = Lcg(members as u64 * 1000 + batch as u64 + dims[1] as u64);
        let net = net(&shape, &mut rng);
        let x = rng.vec(3 * batch * dims[0], 1.0);
        let dy = rng.vec(members * batch * dims[3], 1.0);
        let mut ws = Workspace::new(shape.clone(), Kernel::PORTABLE);
        let mut y = vec![0.0; members * batch * dims[3]];
        let w: Vec<&[f32]> = net.w.iter().map(|v| v.as_slice()).collect();
        let b: Vec<&[f32]> = net.b.iter().map(|v| v.as_slice()).collect();
        ws.forward(&x, 3, &w, &b, &mut y, Keep::NOTHING).unwrap();
        let (want, ..) = reference::<f32>(&shape, &net, &x, 3, &dy, 0);
        close_to(
            "bf16 vs float32",
            &y[..batch * dims[3]],
            &want,
            tolerance::<f32>(),
        );
    });
    assert!(fails.is_err(), "bfloat16 passes met the float32 tolerance");
}

/// The forward and backward outputs of one network on `kernel`, flattened.
fn passes(kernel: Kernel, shape: &MlpShape, inputs: usize) -> Vec<f32> {
    passes_on::<u16>(kernel, shape, inputs, 1)
}

/// [`passes`] with operands `E`, the members spread over `threads` threads.
fn passes_on<E: Operand>(
    kernel: Kernel,
    shape: &MlpShape,
    inputs: usize,
    threads: usize,
) -> Vec<f32> {
    let (members, batch, dims) = (shape.members, shape.batch, shape.dims.clone());
    let mut rng = Lcg(7);
    let net = net(shape, &mut rng);
    let x = rng.vec(inputs * batch * dims[0], 1.0);
    let n_out = *dims.last().unwrap();
    let dy = rng.vec(members * batch * n_out, 1.0);
    let w: Vec<&[f32]> = net.w.iter().map(|v| v.as_slice()).collect();
    let b: Vec<&[f32]> = net.b.iter().map(|v| v.as_slice()).collect();
    let mut ws = Workspace::<E>::with_operands(shape.clone(), kernel);
    ws.set_threads(Threads::new(threads).unwrap());
    assert_eq!(ws.threads(), threads);
    let mut y = vec![f32::NAN; members * batch * n_out];
    let keep = Keep {
        param_grad: true,
        input_grad: true,
    };
    ws.forward(&x, inputs, &w, &b, &mut y, keep).unwrap();
    let mut gx = vec![f32::NAN; inputs * batch * dims[0]];
    let mut gw: Vec<Vec<f32>> = net.w.iter().map(|v| vec![f32::NAN; v.len()]).collect();
    let mut gb: Vec<Vec<f32>> = net.b.iter().map(|v| vec![f32::NAN; v.len()]).collect();
    let grads = ParamGrads {
        weights: gw.iter_mut().map(|v| v.as_mut_slice()).collect(),
        biases: gb.iter_mut().map(|v| v.as_mut_slice()).collect(),
    };
    ws.backward(&dy, Some(&mut gx), Some(grads)).unwrap();
    let mut all = y;
    all.extend(gx);
    all.extend(gw.into_iter().flatten());
    all.extend(gb.into_iter().flatten());
    all
}

#[test]
fn fma_kernels_give_the_same_bits_at_every_vector_width() {
    // each product entry is one chain of fused multiply-adds in a fixed order, and the loops
    // around the products are the same code whatever they are compiled for
    for shape in [
        MlpShape::new(2, 64, vec![12, 64, 32, 3]).unwrap(),
        MlpShape::new(6, 256, vec![33, 128, 128, 1])
            .unwrap()
            .with_layer_norm(true),
    ] {
        let inputs = shape.members / 2;
        let want = passes(Kernel::PORTABLE, &shape, inputs);
        let mut compared = 0;
        for kernel in kernels() {
            if kernel.product() == ensemble_mlp::gemm::Product::AmxTiles
                || kernel == Kernel::PORTABLE
            {
                continue;
            }
            let got = passes(kernel, &shape, inputs);
            let same = got
                .iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "{} differs from the portable loops", kernel.name());
            compared += 1;
        }
        if compared == 0 {
            eprintln!("skipped: no vector FMA kernel runs on this CPU");
        }
    }
}

#[test]
fn float32_operands_give_the_same_bits_on_every_kernel() {
    // float32 products are one FMA chain per entry in one order on every kernel (AMX and
    // AVX512-BF16 hand them to their level's FMA kernel)
    for shape in [
        MlpShape::new(2, 64, vec![12, 64, 32, 3]).unwrap(),
        MlpShape::new(6, 256, vec![33, 128, 128, 1])
            .unwrap()
            .with_layer_norm(true),
    ] {
        let inputs = shape.members / 2;
        let want = passes_on::<f32>(Kernel::PORTABLE, &shape, inputs, 1);
        let others: Vec<Kernel> = kernels()
            .into_iter()
            .filter(|&k| k != Kernel::PORTABLE)
            .collect();
        if others.is_empty() {
            eprintln!("skipped: only the portable kernel runs on this CPU");
        }
        for kernel in others {
            let got = passes_on::<f32>(kernel, &shape, inputs, 1);
            let same = got
                .iter()
                .zip(&want)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(
                same,
                "float32 on {} differs from the portable loops",
                kernel.name()
            );
        }
    }
}

#[test]
fn float32_operands_run_on_the_fma_kernel_of_the_level_asked_for() {
    let shape = MlpShape::new(1, 4, vec![2, 32, 1]).unwrap();
    for kernel in Kernel::available() {
        let ws = Workspace::<f32>::with_operands(shape.clone(), kernel);
        assert_eq!(ws.kernel(), kernel.fma());
        assert_eq!(ws.kernel().product(), ensemble_mlp::Product::Fma);
        assert_eq!(ws.operands(), "fp32");
    }
    assert_eq!(Workspace::new(shape, Kernel::PORTABLE).operands(), "bf16");
}

#[test]
fn every_thread_count_gives_the_same_bits() {
    // members split 1, 2+1, 1+1+1 (three actors) and 6, 3+3, 2+2+2, 1+...+1 (six critics,
    // every agent's input read by two of them: its gradient summed over threads)
    let actors = MlpShape::new(3, 40, vec![10, 64, 32, 4]).unwrap();
    let critics = MlpShape::new(6, 40, vec![33, 48, 1])
        .unwrap()
        .with_layer_norm(true);
    for kernel in kernels() {
        for (shape, inputs) in [(&actors, 3), (&critics, 3), (&critics, 1)] {
            let want = passes_on::<u16>(kernel, shape, inputs, 1);
            let want32 = passes_on::<f32>(kernel, shape, inputs, 1);
            for threads in [2, 3, 6] {
                let got32 = passes_on::<f32>(kernel, shape, inputs, threads);
                assert!(
                    got32
                        .iter()
                        .zip(&want32)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "float32 on {} on {threads} threads, {inputs} inputs",
                    kernel.name()
                );
                let got = passes_on::<u16>(kernel, shape, inputs, threads);
                let same = got
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| a.to_bits() == b.to_bits());
                assert!(
                    same,
                    "{} on {threads} threads, {inputs} inputs",
                    kernel.name()
                );
            }
        }
    }
    assert!(Threads::new(0).is_err());
}

#[test]
fn amx_and_portable_kernels_agree() {
    let Ok(amx) = Kernel::by_name("amx") else {
        eprintln!(
            "skipped: {}",
            Kernel::amx_unavailable_reason().unwrap_or_default()
        );
        return;
    };
    let shape = MlpShape::new(2, 64, vec![12, 64, 32, 3]).unwrap();
    let got = passes(amx, &shape, 2);
    let want: Vec<f64> = passes(Kernel::PORTABLE, &shape, 2)
        .iter()
        .map(|&v| v as f64)
        .collect();
    close("amx vs portable", &got, &want);
}

#[test]
fn backward_without_a_saved_forward_is_an_error() {
    let shape = MlpShape::new(1, 4, vec![2, 32, 1]).unwrap();
    let mut ws = Workspace::new(shape, Kernel::PORTABLE);
    assert_eq!(
        ws.backward(&[0.0; 4], None, None),
        Err(MlpError::NothingSaved)
    );
    let x = [0.5f32; 8];
    let (w0, b0, w1, b1) = ([0.1f32; 64], [0.0f32; 32], [0.1f32; 32], [0.0f32; 1]);
    let mut y = [0.0f32; 4];
    ws.forward(&x, 1, &[&w0, &w1], &[&b0, &b1], &mut y, Keep::NOTHING)
        .unwrap();
    assert_eq!(
        ws.backward(&[0.0; 4], None, None),
        Err(MlpError::NothingSaved)
    );
}

#[test]
fn wrong_lengths_and_shapes_are_errors_naming_the_argument() {
    assert!(MlpShape::new(1, 4, vec![2, 1]).is_err());
    assert!(MlpShape::new(0, 4, vec![2, 8, 1]).is_err());
    let shape = MlpShape::new(1, 4, vec![2, 32, 1]).unwrap();
    let mut ws = Workspace::new(shape, Kernel::PORTABLE);
    let (w0, b0, w1, b1) = ([0.1f32; 64], [0.0f32; 32], [0.1f32; 32], [0.0f32; 1]);
    let mut y = [0.0f32; 4];
    let err = ws
        .forward(
            &[0.0; 7],
            1,
            &[&w0, &w1],
            &[&b0, &b1],
            &mut y,
            Keep::NOTHING,
        )
        .unwrap_err();
    assert!(err.to_string().starts_with("x:"), "{err}");
    let err = ws
        .forward(
            &[0.0; 8],
            1,
            &[&w0, &w1[..31]],
            &[&b0, &b1],
            &mut y,
            Keep::NOTHING,
        )
        .unwrap_err();
    assert!(err.to_string().starts_with("weights[1]:"), "{err}");
    ws.forward(
        &[0.0; 8],
        1,
        &[&w0, &w1],
        &[&b0, &b1],
        &mut y,
        Keep {
            param_grad: true,
            input_grad: false,
        },
    )
    .unwrap();
    let mut gx = [0.0f32; 8];
    let err = ws.backward(&[0.0; 4], Some(&mut gx), None).unwrap_err();
    assert!(err.to_string().starts_with("grad_x:"), "{err}");
    let err = ws
        .forward(
            &[0.0; 16],
            2,
            &[&w0, &w1],
            &[&b0, &b1],
            &mut y,
            Keep::NOTHING,
        )
        .unwrap_err();
    assert!(err.to_string().starts_with("inputs:"), "{err}");
}
