//! INT8 dot products for the matcher, picked once per process by CPU feature detection:
//! AVX-512 VNNI (`vpdpbusd`), AVX2 (`vpmaddwd` on sign-extended bytes), or portable code
//! that any target compiles (baseline x86-64 is SSE2; a factory PC may lack AVX-512).
//!
//! All three give the same exact `i32` for any `i8` inputs (tests compare them on random
//! and extreme data). `DCSPOSE_SIMD=portable|avx2|avx512vnni` in the environment caps the
//! choice (for benchmarks of the portable path); a kernel the CPU lacks is never used.
//!
//! This is the one module of the crate with `unsafe`: calling a `#[target_feature]`
//! function, which is sound only after the runtime check that the CPU has the feature,
//! and unaligned SIMD loads within the slices' bounds.
#![allow(unsafe_code)]

use std::sync::atomic::{AtomicU8, Ordering};

/// An instruction-set path of [`dot_i8`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Kernel {
    /// Plain Rust, auto-vectorised for the build target.
    Portable,
    /// AVX2: bytes sign-extended to 16 bits, `vpmaddwd`.
    Avx2,
    /// AVX-512 BW + VNNI: `vpdpbusd` on bytes biased to unsigned.
    Avx512Vnni,
}

impl Kernel {
    /// The name used by `DCSPOSE_SIMD` and in benchmark tables.
    pub fn name(self) -> &'static str {
        match self {
            Kernel::Portable => "portable",
            Kernel::Avx2 => "avx2",
            Kernel::Avx512Vnni => "avx512vnni",
        }
    }

    /// Whether this CPU can run the kernel.
    pub fn supported(self) -> bool {
        match self {
            Kernel::Portable => true,
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(target_arch = "x86_64")]
            Kernel::Avx512Vnni => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx512bw")
                    && std::arch::is_x86_feature_detected!("avx512vnni")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

const UNSET: u8 = u8::MAX;
static CHOSEN: AtomicU8 = AtomicU8::new(UNSET);

fn from_u8(v: u8) -> Kernel {
    match v {
        2 => Kernel::Avx512Vnni,
        1 => Kernel::Avx2,
        _ => Kernel::Portable,
    }
}

/// The kernel [`dot_i8`] uses: the best the CPU supports, capped by `DCSPOSE_SIMD`
/// (an unknown value is ignored). Decided on first use.
pub fn kernel() -> Kernel {
    let v = CHOSEN.load(Ordering::Relaxed);
    if v != UNSET {
        return from_u8(v);
    }
    let cap = match std::env::var("DCSPOSE_SIMD").ok().as_deref() {
        Some("portable") => Kernel::Portable,
        Some("avx2") => Kernel::Avx2,
        _ => Kernel::Avx512Vnni,
    };
    let k = [Kernel::Avx512Vnni, Kernel::Avx2, Kernel::Portable]
        .into_iter()
        .find(|k| *k <= cap && k.supported())
        .unwrap_or(Kernel::Portable);
    CHOSEN.store(k as u8, Ordering::Relaxed);
    k
}

/// Dot product of two equally long INT8 slices with `i32` accumulation (exact while no
/// partial sum passes `i32`: any length up to 65,536 values). Extra elements of the longer
/// slice are ignored.
#[inline]
pub fn dot_i8(a: &[i8], b: &[i8]) -> i32 {
    match kernel() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: kernel() returns Avx512Vnni only when the CPU has avx512f/bw/vnni.
        Kernel::Avx512Vnni => unsafe { x86::dot_vnni(a, b) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: kernel() returns Avx2 only when the CPU has avx2.
        Kernel::Avx2 => unsafe { x86::dot_avx2(a, b) },
        _ => dot_portable(a, b),
    }
}

/// [`dot_i8`] with a given kernel; `None` when this CPU lacks it (for tests and benches).
pub fn dot_with(k: Kernel, a: &[i8], b: &[i8]) -> Option<i32> {
    if !k.supported() {
        return None;
    }
    Some(match k {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: checked just above.
        Kernel::Avx512Vnni => unsafe { x86::dot_vnni(a, b) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: checked just above.
        Kernel::Avx2 => unsafe { x86::dot_avx2(a, b) },
        _ => dot_portable(a, b),
    })
}

/// Portable dot product: blocks of 64 bytes into 16 `i32` lanes, multiplied as `i16`
/// (so that the compiler can use `pmaddwd`).
#[inline]
pub fn dot_portable(a: &[i8], b: &[i8]) -> i32 {
    let mut acc = [0i32; 16];
    let mut ca = a.chunks_exact(64);
    let mut cb = b.chunks_exact(64);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for j in 0..4 {
            for i in 0..16 {
                acc[i] += (x[16 * j + i] as i16 * y[16 * j + i] as i16) as i32;
            }
        }
    }
    let mut s: i32 = acc.iter().sum();
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += *x as i32 * *y as i32;
    }
    s
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// AVX-512 VNNI: `vpdpbusd` multiplies unsigned by signed bytes, so `a` is biased to
    /// `a + 128` (an XOR of the sign bit) and `128 * sum(b)` (a second `vpdpbusd` with
    /// ones) is subtracted. Each lane adds at most 4 * 255 * 128 per 64 bytes.
    #[target_feature(enable = "avx512f,avx512bw,avx512vnni")]
    pub(super) unsafe fn dot_vnni(a: &[i8], b: &[i8]) -> i32 {
        let n = a.len().min(b.len());
        let bias = _mm512_set1_epi8(i8::MIN);
        let ones = _mm512_set1_epi8(1);
        let mut acc = _mm512_setzero_si512();
        let mut sum_b = _mm512_setzero_si512();
        let mut i = 0;
        while i + 64 <= n {
            // SAFETY: i + 64 <= n <= both lengths; loadu has no alignment requirement.
            let (va, vb) = unsafe {
                (
                    _mm512_loadu_si512(a.as_ptr().add(i).cast()),
                    _mm512_loadu_si512(b.as_ptr().add(i).cast()),
                )
            };
            acc = _mm512_dpbusd_epi32(acc, _mm512_xor_si512(va, bias), vb);
            sum_b = _mm512_dpbusd_epi32(sum_b, ones, vb);
            i += 64;
        }
        let mut s = _mm512_reduce_add_epi32(acc)
            .wrapping_sub(_mm512_reduce_add_epi32(sum_b).wrapping_mul(128));
        for j in i..n {
            s += a[j] as i32 * b[j] as i32;
        }
        s
    }

    /// AVX2: 16 bytes at a time sign-extended to 16 bits, `vpmaddwd` into 8 lanes.
    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn dot_avx2(a: &[i8], b: &[i8]) -> i32 {
        let n = a.len().min(b.len());
        let mut acc0 = _mm256_setzero_si256();
        let mut acc1 = _mm256_setzero_si256();
        let mut i = 0;
        while i + 32 <= n {
            // SAFETY: i + 32 <= n <= both lengths; loadu has no alignment requirement.
            let (a0, a1, b0, b1) = unsafe {
                (
                    _mm_loadu_si128(a.as_ptr().add(i).cast()),
                    _mm_loadu_si128(a.as_ptr().add(i + 16).cast()),
                    _mm_loadu_si128(b.as_ptr().add(i).cast()),
                    _mm_loadu_si128(b.as_ptr().add(i + 16).cast()),
                )
            };
            let p0 = _mm256_madd_epi16(_mm256_cvtepi8_epi16(a0), _mm256_cvtepi8_epi16(b0));
            let p1 = _mm256_madd_epi16(_mm256_cvtepi8_epi16(a1), _mm256_cvtepi8_epi16(b1));
            acc0 = _mm256_add_epi32(acc0, p0);
            acc1 = _mm256_add_epi32(acc1, p1);
            i += 32;
        }
        let acc = _mm256_add_epi32(acc0, acc1);
        let lo = _mm256_castsi256_si128(acc);
        let hi = _mm256_extracti128_si256::<1>(acc);
        let v = _mm_add_epi32(lo, hi);
        let v = _mm_add_epi32(v, _mm_shuffle_epi32::<0b01_00_11_10>(v));
        let v = _mm_add_epi32(v, _mm_shuffle_epi32::<0b10_11_00_01>(v));
        let mut s = _mm_cvtsi128_si32(v);
        for j in i..n {
            s += a[j] as i32 * b[j] as i32;
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn naive(a: &[i8], b: &[i8]) -> i32 {
        a.iter().zip(b).map(|(x, y)| *x as i32 * *y as i32).sum()
    }

    const ALL: [Kernel; 3] = [Kernel::Portable, Kernel::Avx2, Kernel::Avx512Vnni];

    #[test]
    fn every_kernel_is_exact_on_random_and_extreme_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // Lengths around the block sizes (16, 32, 64) and a full 28x28x16 map.
        for len in [0usize, 1, 15, 16, 31, 33, 63, 64, 65, 127, 200, 12_544] {
            let a: Vec<i8> = (0..len).map(|_| rng.random()).collect();
            let b: Vec<i8> = (0..len).map(|_| rng.random()).collect();
            let want = naive(&a, &b);
            for k in ALL {
                if let Some(got) = dot_with(k, &a, &b) {
                    assert_eq!(got, want, "{} at length {len}", k.name());
                }
            }
        }
        // All -128 and all 127: the largest magnitudes, including the biased VNNI path.
        for (x, y) in [(-128i8, -128i8), (-128, 127), (127, 127), (-127, 127)] {
            let a = vec![x; 12_544];
            let b = vec![y; 12_544];
            for k in ALL {
                if let Some(got) = dot_with(k, &a, &b) {
                    assert_eq!(got, naive(&a, &b), "{} for {x} x {y}", k.name());
                }
            }
        }
    }

    #[test]
    fn the_chosen_kernel_is_supported_and_used() {
        let k = kernel();
        assert!(k.supported(), "{}", k.name());
        let a: Vec<i8> = (0..100).map(|i| (i as i8).wrapping_mul(7)).collect();
        let b: Vec<i8> = (0..100).map(|i| 50 - i as i8).collect();
        assert_eq!(dot_i8(&a, &b), naive(&a, &b));
        assert!(Kernel::Portable.supported());
    }
}
