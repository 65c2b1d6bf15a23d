//! Machine limits for roofline comparisons: peak f32 FMA rate, peak int16 multiply-accumulate
//! rate (the integer kernel's `vpmaddwd`) and read bandwidth, measured on the calling thread
//! (one core); and the tools a benchmark uses to show that subnormal numbers do not arise in
//! what it times (flush-to-zero runs and output fingerprints).

use crate::kernels::Isa;
use std::hint::black_box;
use std::time::Instant;

/// Timed runs of each peak loop; the best is kept (the other core may be busy).
const PEAK_RUNS: usize = 7;

/// Peak single-core f32 fused multiply-adds per second with the best instruction set.
pub fn peak_fma_per_second() -> f64 {
    const ITERS: usize = 2_000_000;
    let mut best = 0.0f64;
    for _ in 0..PEAK_RUNS {
        let t = Instant::now();
        let lanes_x_acc = fma_loop(ITERS);
        let s = t.elapsed().as_secs_f64();
        best = best.max((ITERS * lanes_x_acc) as f64 / s);
    }
    best
}

fn fma_loop(iters: usize) -> usize {
    match Isa::detect() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `detect` returned Avx512, so the CPU has AVX-512F.
        Isa::Avx512 => unsafe { fma_loop_avx512(iters) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `detect` returned Avx2Fma, so the CPU has AVX2 and FMA.
        Isa::Avx2Fma => unsafe { fma_loop_avx2(iters) },
        _ => fma_loop_portable(iters),
    }
}

// The probes are written with the FMA instructions themselves, not left to the
// auto-vectoriser: a loop it does not vectorise (or an `f32::mul_add` that becomes a libm
// `fmaf` call) runs 100× below the hardware, which is how an earlier probe printed 0.3 GFMA/s
// on an AVX-512 Xeon. Every chain is `v = v·m + c` with m = 0.999999 and c = 1e-7, which
// settles at c / (1 − m) = 0.1: the values stay normal (no subnormal assists) at any length.

/// 12 independent chains of 16-lane FMAs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fma_loop_avx512(iters: usize) -> usize {
    use std::arch::x86_64::*;
    const CHAINS: usize = 12;
    let m = _mm512_set1_ps(black_box(0.999_999));
    let c = _mm512_set1_ps(black_box(1e-7));
    let mut acc: [__m512; CHAINS] = [_mm512_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm512_fmadd_ps(*a, m, c);
        }
    }
    let mut total = _mm512_setzero_ps();
    for a in acc {
        total = _mm512_add_ps(total, a);
    }
    black_box(_mm512_reduce_add_ps(total));
    CHAINS * 16
}

/// 12 independent chains of 8-lane FMAs.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_loop_avx2(iters: usize) -> usize {
    use std::arch::x86_64::*;
    const CHAINS: usize = 12;
    let m = _mm256_set1_ps(black_box(0.999_999));
    let c = _mm256_set1_ps(black_box(1e-7));
    let mut acc: [__m256; CHAINS] = [_mm256_set1_ps(1.0); CHAINS];
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm256_fmadd_ps(*a, m, c);
        }
    }
    let mut sink = [0f32; 8];
    let mut total = _mm256_setzero_ps();
    for a in acc {
        total = _mm256_add_ps(total, a);
    }
    // SAFETY: `sink` holds 8 f32.
    unsafe { _mm256_storeu_ps(sink.as_mut_ptr(), total) };
    black_box(sink);
    CHAINS * 8
}

/// 8 independent scalar chains (multiply and add; no FMA assumed).
fn fma_loop_portable(iters: usize) -> usize {
    let mut acc = [1.0f32; 8];
    let (m, c) = (black_box(0.999_999f32), black_box(1e-7f32));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = *a * m + c;
        }
    }
    black_box(acc);
    8
}

/// The cores' nominal clock in Hz (Linux `/proc/cpuinfo`, first `cpu MHz`), if known.
pub fn nominal_clock_hz() -> Option<f64> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let line = info.lines().find(|l| l.starts_with("cpu MHz"))?;
    let mhz: f64 = line.split_once(':')?.1.trim().parse().ok()?;
    (mhz > 0.0).then_some(mhz * 1e6)
}

/// Peak single-core int16×int16→int32 multiply-accumulates per second, as the integer kernel
/// does them (AVX2 `vpmaddwd` + `vpaddd`: 16 per instruction pair; portable: scalar int32).
pub fn peak_int_mac_per_second() -> f64 {
    const ITERS: usize = 1_000_000;
    let mut best = 0.0f64;
    for _ in 0..PEAK_RUNS {
        let t = Instant::now();
        let macs = int_mac_loop(ITERS);
        let s = t.elapsed().as_secs_f64();
        best = best.max((ITERS * macs) as f64 / s);
    }
    best
}

fn int_mac_loop(iters: usize) -> usize {
    match Isa::detect() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `detect` returned an AVX2-capable instruction set.
        Isa::Avx512 | Isa::Avx2Fma => unsafe { int_mac_loop_avx2(iters) },
        _ => {
            // Scalar: 8 independent chains of `acc += a·b + c·d` in wrapping int32.
            let mut acc = [1i32; 8];
            let m = black_box([3i32, -5, 7, 11]);
            for _ in 0..iters {
                for a in acc.iter_mut() {
                    *a = a
                        .wrapping_mul(m[0])
                        .wrapping_add(a.wrapping_mul(m[1]))
                        .wrapping_add(m[2]);
                }
            }
            black_box(acc);
            8 * 2
        }
    }
}

/// 12 independent chains `v = v + madd(v, m)`: each madd is 16 int16 multiply-adds and
/// depends on the previous one of its chain, so the loop cannot be hoisted.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn int_mac_loop_avx2(iters: usize) -> usize {
    use std::arch::x86_64::*;
    const CHAINS: usize = 12;
    let m = _mm256_set1_epi16(black_box(3));
    let mut acc: [__m256i; CHAINS] = std::array::from_fn(|k| _mm256_set1_epi32(k as i32 + 1));
    for _ in 0..iters {
        for a in acc.iter_mut() {
            *a = _mm256_add_epi32(*a, _mm256_madd_epi16(*a, m));
        }
    }
    let mut sink = [0i32; 8];
    let mut total = _mm256_setzero_si256();
    for a in acc {
        total = _mm256_xor_si256(total, a);
    }
    // SAFETY: `sink` holds 8 i32.
    unsafe { _mm256_storeu_si256(sink.as_mut_ptr().cast(), total) };
    black_box(sink);
    CHAINS * 16
}

/// Read bandwidth in bytes per second for a working set of `bytes` (summing f32 values),
/// best of several passes after a warm-up pass.
pub fn read_bandwidth(bytes: usize) -> f64 {
    let n = (bytes / 4).max(1024);
    let buf: Vec<f32> = (0..n).map(|k| (k & 7) as f32).collect();
    let passes = (256 << 20) / (n * 4) + 2;
    black_box(sum(&buf));
    let mut best = 0.0f64;
    for _ in 0..passes.min(50) {
        let t = Instant::now();
        black_box(sum(black_box(&buf)));
        best = best.max((n * 4) as f64 / t.elapsed().as_secs_f64());
    }
    best
}

fn sum(v: &[f32]) -> f32 {
    match Isa::detect() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as in `fma_loop`.
        Isa::Avx512 => unsafe { sum_avx512(v) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as in `fma_loop`.
        Isa::Avx2Fma => unsafe { sum_avx2(v) },
        _ => sum_generic::<32>(v),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn sum_avx512(v: &[f32]) -> f32 {
    sum_generic::<64>(v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sum_avx2(v: &[f32]) -> f32 {
    sum_generic::<32>(v)
}

#[inline(always)]
fn sum_generic<const L: usize>(v: &[f32]) -> f32 {
    let mut acc = [0.0f32; L];
    let chunks = v.chunks_exact(L);
    let rest: f32 = chunks.remainder().iter().sum();
    for c in chunks {
        for l in 0..L {
            acc[l] += c[l];
        }
    }
    acc.iter().sum::<f32>() + rest
}

/// Median and 99th percentile of `samples` (sorted in place), in the samples' unit.
pub fn median_p99(samples: &mut [f64]) -> (f64, f64) {
    if samples.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    samples.sort_by(f64::total_cmp);
    let pick = |q: f64| samples[((samples.len() - 1) as f64 * q).round() as usize];
    (pick(0.5), pick(0.99))
}

/// The CPU's model name with its family and model numbers (Linux `/proc/cpuinfo`), to print
/// beside every figure, e.g. `AMD EPYC (family 26, model 2)`: virtual machines often show only
/// the vendor's line name, and the numbers tell its generations apart (AMD family 25 is Zen 3
/// and 4, 26 Zen 5). `unknown CPU` elsewhere.
pub fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|info| cpu_model_in(&info))
        .unwrap_or_else(|| "unknown CPU".into())
}

/// [`cpu_model`] from the text of `/proc/cpuinfo` (its first processor).
fn cpu_model_in(info: &str) -> Option<String> {
    let field = |key: &str| {
        info.lines()
            .find(|l| l.split_once(':').is_some_and(|(k, _)| k.trim() == key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let name = field("model name")?;
    Some(match (field("cpu family"), field("model")) {
        (Some(family), Some(model)) => format!("{name} (family {family}, model {model})"),
        _ => name,
    })
}

/// Runs `f` with flush-to-zero (subnormal results become 0) and denormals-are-zero (subnormal
/// inputs read as 0) set in this thread's SSE control register, restored after; `None` where
/// there is none.
pub fn with_subnormals_flushed<T>(f: impl FnOnce() -> T) -> Option<T> {
    #[cfg(target_arch = "x86_64")]
    {
        const FTZ: u32 = 1 << 15;
        const DAZ: u32 = 1 << 6;
        let mut saved = 0u32;
        // SAFETY: `stmxcsr`/`ldmxcsr` read and write the 4-byte control word at the address
        // given; setting FTZ and DAZ changes only how subnormals round, and the saved word is
        // put back.
        unsafe { std::arch::asm!("stmxcsr [{}]", in(reg) &mut saved, options(nostack)) };
        let flushed = saved | FTZ | DAZ;
        unsafe { std::arch::asm!("ldmxcsr [{}]", in(reg) &flushed, options(nostack)) };
        let out = f();
        unsafe { std::arch::asm!("ldmxcsr [{}]", in(reg) &saved, options(nostack)) };
        Some(out)
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        let _ = f;
        None
    }
}

/// Whether this thread flushes subnormals (flush-to-zero set).
pub fn flushes_subnormals() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        let mut csr = 0u32;
        // SAFETY: as in `with_subnormals_flushed`; this only reads the control word.
        unsafe { std::arch::asm!("stmxcsr [{}]", in(reg) &mut csr, options(nostack)) };
        csr & (1 << 15) != 0
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// The FNV-1a hash's start value, for [`fnv1a`].
pub const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

/// FNV-1a over `bytes`, folded into `hash` (from [`FNV_START`]): a fingerprint of a run's
/// outputs, to show two runs computed the same bits.
pub fn fnv1a(hash: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(hash, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_is_named_with_its_family_and_model() {
        let info = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n\
                    model name\t: AMD EPYC\nstepping\t: 1\n\nprocessor\t: 1\ncpu family\t: 99\n";
        assert_eq!(
            cpu_model_in(info).as_deref(),
            Some("AMD EPYC (family 26, model 2)")
        );
        // Without the numbers (another kernel's format) the name alone; without a name, none.
        assert_eq!(
            cpu_model_in("model name : Some CPU\n").as_deref(),
            Some("Some CPU")
        );
        assert_eq!(cpu_model_in("cpu family : 6\n"), None);
    }
}
