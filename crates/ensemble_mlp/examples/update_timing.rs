//! Times (the fastest of 7 rounds) one whole native (MA)SAC update on the learners' shapes
//! (MASAC: 3 agents, 6 critics `[33, 128, 128, 1]`, 3 actors `[10, 128, 128, 2]`; SAC: one
//! agent, 2 critics `[21, 128, 128, 1]`, an actor `[18, 128, 128, 6]`; batch 256) on one
//! thread and on two, on each kernel this CPU can run (or `MASAC_SIMD`'s alone), with bfloat16
//! operands and with float32 ones (`OPERANDS=bf16` or `fp32`: those alone):
//! `cargo run --release -p ensemble_mlp --example update_timing [-- ROUNDS STEPS [LEARNER
//! THREADS]]` (`LEARNER THREADS`, e.g. `MASAC 2`: that one alone, the run to count
//! instructions per thread with `valgrind --tool=callgrind --separate-threads=yes`).

use ensemble_mlp::{AdamSlots, Batch, Hyper, Kernel, Operand, Params, SacShape, SacUpdate};
use std::time::Instant;

/// One optimiser's state: first and second moments and step counts, per tensor.
type Slots = (Vec<Vec<f32>>, Vec<Vec<f32>>, Vec<Vec<f32>>);

/// One learner's arrays, owned.
struct Learner {
    actor: Vec<Vec<f32>>,
    critic: Vec<Vec<f32>>,
    target: Vec<Vec<f32>>,
    log_alpha: Vec<f32>,
    /// (exp_avg, exp_avg_sq, step) per optimiser: actor, critic, temperature
    adam: [Slots; 3],
}

fn tensors(dims: &[usize], members: usize, seed: &mut u32) -> Vec<Vec<f32>> {
    let mut t = Vec::new();
    for l in 0..dims.len() - 1 {
        let scale = 1.0 / (dims[l] as f32).sqrt();
        t.push(random(members * dims[l] * dims[l + 1], scale, seed));
        t.push(random(members * dims[l + 1], scale, seed));
    }
    t
}

fn random(len: usize, scale: f32, seed: &mut u32) -> Vec<f32> {
    (0..len)
        .map(|_| {
            *seed = seed.wrapping_mul(1664525).wrapping_add(1013904223);
            ((*seed >> 8) as f32 / (1u32 << 24) as f32 - 0.5) * 2.0 * scale
        })
        .collect()
}

fn slots(like: &[Vec<f32>]) -> Slots {
    (
        like.iter().map(|v| vec![0.0; v.len()]).collect(),
        like.iter().map(|v| vec![0.0; v.len()]).collect(),
        like.iter().map(|_| vec![0.0; 1]).collect(),
    )
}

fn muts(v: &mut [Vec<f32>]) -> Vec<&mut [f32]> {
    v.iter_mut().map(|t| t.as_mut_slice()).collect()
}

/// Seconds per update, the fastest of `rounds` rounds of `steps` updates, and the share of
/// the networks' passes in the last round.
fn time<E: Operand>(
    shape: &SacShape,
    kernel: Kernel,
    threads: usize,
    rounds: usize,
    steps: usize,
) -> (f64, f64) {
    let (n, obs, act, b) = (shape.agents, shape.obs, shape.act, shape.batch);
    let mut seed = 7u32;
    let mut ad = vec![obs];
    ad.extend(&shape.actor_hidden);
    ad.push(2 * act);
    let mut cd = vec![n * (obs + act)];
    cd.extend(&shape.critic_hidden);
    cd.push(1);
    let actor = tensors(&ad, n, &mut seed);
    let critic = tensors(&cd, 2 * n, &mut seed);
    let mut l = Learner {
        target: critic.clone(),
        adam: [slots(&actor), slots(&critic), slots(&[vec![0.0; n]])],
        actor,
        critic,
        log_alpha: vec![-1.0; n],
    };
    let inputs = random(2 * b * n * obs, 1.0, &mut seed);
    let action = random(b * n * act, 1.0, &mut seed);
    let reward = random(b * n, 1.0, &mut seed);
    let discount = vec![0.99; b];
    let noise = random(2 * n * b * act, 1.0, &mut seed);
    let batch = Batch {
        inputs: &inputs,
        action: &action,
        reward: &reward,
        discount: &discount,
        noise: &noise,
    };
    let h = Hyper {
        lr: 3e-4,
        beta1: 0.9,
        beta2: 0.999,
        eps: 1e-8,
        tau: 0.005,
        target_entropy: -(act as f32),
        autotune_alpha: true,
    };
    let mut update = SacUpdate::<E>::with_operands(shape.clone(), None, kernel).unwrap();
    update.set_threads(threads).unwrap();
    let [aa, ca, la] = &mut l.adam;
    let mut p = Params {
        actor: muts(&mut l.actor),
        critic: muts(&mut l.critic),
        target: muts(&mut l.target),
        log_alpha: &mut l.log_alpha,
        actor_adam: AdamSlots {
            exp_avg: muts(&mut aa.0),
            exp_avg_sq: muts(&mut aa.1),
            step: muts(&mut aa.2),
        },
        critic_adam: AdamSlots {
            exp_avg: muts(&mut ca.0),
            exp_avg_sq: muts(&mut ca.1),
            step: muts(&mut ca.2),
        },
        alpha_adam: AdamSlots {
            exp_avg: muts(&mut la.0),
            exp_avg_sq: muts(&mut la.1),
            step: muts(&mut la.2),
        },
    };
    for _ in 0..steps.min(20) {
        update.step(&mut p, &batch, &h).unwrap();
    }
    let mut best = f64::INFINITY;
    let mut passes = 0.0;
    for _ in 0..rounds {
        let before = update.times();
        let t = Instant::now();
        for _ in 0..steps {
            update.step(&mut p, &batch, &h).unwrap();
        }
        let dt = t.elapsed().as_secs_f64() / steps as f64;
        let after = update.times();
        if dt < best {
            best = dt;
            passes = (after.passes - before.passes) / (after.total - before.total);
        }
    }
    if std::env::var_os("UPDATE_DIGEST").is_some() {
        // the parameters' bits after every step run: equal digests, equal updates
        let mut digest = 0xcbf2_9ce4_8422_2325u64;
        for t in p.actor.iter().chain(&p.critic).chain(&p.target) {
            for v in t.iter() {
                digest = (digest ^ v.to_bits() as u64).wrapping_mul(0x100_0000_01b3);
            }
        }
        println!("{} threads: digest {digest:016x}", threads);
    }
    (best, passes)
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let number = |k: usize, default: usize| args.get(k).map_or(default, |a| a.parse().unwrap());
    let (rounds, steps) = (number(0, 7), number(1, 100));
    let only = args.get(2).map(|name| (name.clone(), number(3, 1)));
    let kernels = match std::env::var(ensemble_mlp::KERNEL_ENV) {
        Ok(name) if !name.is_empty() => vec![Kernel::by_name(&name).unwrap()],
        _ => Kernel::available(),
    };
    let shape = |agents, obs, act| SacShape {
        agents,
        obs,
        act,
        batch: 256,
        actor_hidden: vec![128, 128],
        critic_hidden: vec![128, 128],
        critic_layer_norm: false,
    };
    let learners = [("MASAC", shape(3, 10, 1)), ("SAC", shape(1, 18, 3))];
    let operands = std::env::var("OPERANDS").unwrap_or_default();
    for kernel in kernels {
        if kernel == Kernel::PORTABLE {
            continue;
        }
        if operands != "fp32" {
            run::<u16>(kernel, &learners, &only, rounds, steps);
        }
        if operands != "bf16" {
            run::<f32>(kernel, &learners, &only, rounds, steps);
        }
    }
}

/// The rows of one kernel and one kind of operands.
fn run<E: Operand>(
    kernel: Kernel,
    learners: &[(&str, SacShape)],
    only: &Option<(String, usize)>,
    rounds: usize,
    steps: usize,
) {
    for (name, shape) in learners {
        if let Some((only, threads)) = &only {
            if only == name {
                let (t, p) = time::<E>(shape, kernel, *threads, rounds, steps);
                println!(
                    "{} {} {name}: {threads} threads {:.0} updates/s ({:.3} ms, passes {:.0} %)",
                    kernel.name(),
                    E::NAME,
                    1.0 / t,
                    t * 1e3,
                    p * 100.0
                );
            }
            continue;
        }
        let (one, p1) = time::<E>(shape, kernel, 1, rounds, steps);
        let (two, p2) = time::<E>(shape, kernel, 2, rounds, steps);
        println!(
            "{} {} {name}: 1 thread {:.0} updates/s ({:.3} ms, passes {:.0} %), 2 threads {:.0} updates/s ({:.3} ms, passes {:.0} %), x{:.2}",
            kernel.name(),
            E::NAME,
            1.0 / one,
            one * 1e3,
            p1 * 100.0,
            1.0 / two,
            two * 1e3,
            p2 * 100.0,
            one / two
        );
    }
}
