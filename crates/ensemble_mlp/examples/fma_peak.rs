//! The CPU's peak float32 FMA throughput at 256 and 512 bits (independent chains of fused
//! multiply-adds, enough of them to cover the FMA latency on every pipe), on one thread and on
//! two at once, against the GFLOP/s of the products' kernels (the learners' 256 x 128 x 128
//! product) at each level: whether a kernel is bound by its width's peak or has headroom.
//! `cargo run --release -p ensemble_mlp --example fma_peak`.

use ensemble_mlp::gemm::gemm;
use ensemble_mlp::Kernel;
use std::time::Instant;

/// Independent accumulator chains per thread: 2 FMA pipes x 4 cycles of latency need 8; 12
/// leave room for the loop's own instructions and fit AVX2's 16 registers.
#[cfg(target_arch = "x86_64")]
const CHAINS: usize = 12;
#[cfg(target_arch = "x86_64")]
const ITERS: usize = 20_000_000;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chains_256(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let a = _mm256_set1_ps(0.999_999);
    let b = _mm256_set1_ps(1e-7);
    let mut acc = [_mm256_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for c in acc.iter_mut() {
            *c = _mm256_fmadd_ps(*c, a, b);
        }
    }
    let mut s = _mm256_setzero_ps();
    for c in acc {
        s = _mm256_add_ps(s, c);
    }
    let mut out = [0f32; 8];
    _mm256_storeu_ps(out.as_mut_ptr(), s);
    out.iter().sum()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn chains_512(iters: usize) -> f32 {
    use std::arch::x86_64::*;
    let a = _mm512_set1_ps(0.999_999);
    let b = _mm512_set1_ps(1e-7);
    let mut acc = [_mm512_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for c in acc.iter_mut() {
            *c = _mm512_fmadd_ps(*c, a, b);
        }
    }
    let mut s = _mm512_setzero_ps();
    for c in acc {
        s = _mm512_add_ps(s, c);
    }
    _mm512_reduce_add_ps(s)
}

/// GFLOP/s of `lanes`-wide chains on `threads` threads at once (the fastest of 5 rounds; the
/// sum over the threads).
#[cfg(target_arch = "x86_64")]
fn peak(lanes: usize, threads: usize) -> f64 {
    let run = move || -> f32 {
        // SAFETY: called only where the CPU has the features (checked in `main`)
        unsafe {
            match lanes {
                8 => chains_256(std::hint::black_box(ITERS)),
                _ => chains_512(std::hint::black_box(ITERS)),
            }
        }
    };
    let mut best = f64::INFINITY;
    for _ in 0..5 {
        let t = Instant::now();
        let handles: Vec<_> = (0..threads).map(|_| std::thread::spawn(run)).collect();
        let sum: f32 = handles.into_iter().map(|h| h.join().unwrap()).sum();
        std::hint::black_box(sum);
        best = best.min(t.elapsed().as_secs_f64());
    }
    (threads * ITERS * CHAINS * lanes * 2) as f64 / best / 1e9
}

/// GFLOP/s of `kernel`'s 256 x 128 x 128 product (the fastest of 7 rounds).
fn product(kernel: Kernel) -> f64 {
    let (m, n, kd) = (256, 128, 128);
    let a: Vec<u16> = (0..m * kd).map(|i| 0x3f80 + (i % 7) as u16).collect();
    let bp: Vec<u16> = (0..kd * n).map(|i| 0x3f00 + (i % 5) as u16).collect();
    let mut c = vec![0f32; m * n];
    let reps = if kernel == Kernel::PORTABLE { 20 } else { 1000 };
    let mut best = f64::INFINITY;
    for _ in 0..7 {
        let t = Instant::now();
        for _ in 0..reps {
            gemm(kernel, &mut c, &a, kd, &bp, m, n, kd);
            std::hint::black_box(&mut c);
        }
        best = best.min(t.elapsed().as_secs_f64() / reps as f64);
    }
    2.0 * (m * n * kd) as f64 / best / 1e9
}

/// The 256- and 512-bit FMA peaks on one thread, where the CPU has them (printed with the
/// two-thread figures).
#[cfg(target_arch = "x86_64")]
fn x86_peaks() -> (Option<f64>, Option<f64>) {
    let has256 = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    let has512 = std::is_x86_feature_detected!("avx512f");
    let (mut p256, mut p512) = (None, None);
    if has256 {
        let (one, two) = (peak(8, 1), peak(8, 2));
        println!("peak FMA 256-bit: {one:.0} GFLOP/s on 1 thread, {two:.0} on 2 threads at once");
        p256 = Some(one);
    }
    if has512 {
        let (one, two) = (peak(16, 1), peak(16, 2));
        println!("peak FMA 512-bit: {one:.0} GFLOP/s on 1 thread, {two:.0} on 2 threads at once");
        p512 = Some(one);
    }
    if let (Some(a), Some(b)) = (p256, p512) {
        println!("512-bit / 256-bit peak: {:.2}", b / a);
    }
    (p256, p512)
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    let (p256, p512) = x86_peaks();
    #[cfg(not(target_arch = "x86_64"))]
    let (p256, p512): (Option<f64>, Option<f64>) = {
        println!("the FMA peaks are measured on x86-64 only; the products of this CPU's kernels:");
        (None, None)
    };
    for kernel in Kernel::available() {
        let g = product(kernel);
        let of = match kernel.name() {
            "avx2" => p256.map(|p| format!(", {:.0} % of the 256-bit peak", g / p * 100.0)),
            "avx512" => p512.map(|p| format!(", {:.0} % of the 512-bit peak", g / p * 100.0)),
            _ => None,
        };
        println!(
            "{} product 256x128x128: {g:.0} GFLOP/s{}",
            kernel.name(),
            of.unwrap_or_default()
        );
    }
}
