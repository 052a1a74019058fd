//! The element-wise loops (activations, Adam) are plain Rust written so that they vectorize:
//! no branches, only selects, and no float-to-int `as` cast (it saturates, which keeps a
//! loop scalar). The engine is built for baseline x86-64, where that means 4 lanes of SSE2;
//! [`vectorized`] runs a loop inside a function compiled for AVX-512 (16 lanes) or AVX2
//! (8 lanes) when the CPU has it. The loop's functions are `#[inline(always)]` so that they
//! are compiled there, with those instructions.

/// Runs `kernel` compiled for the widest vector instructions of this CPU.
#[inline(always)]
pub(super) fn vectorized<R>(kernel: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: `avx512` only enables AVX-512F, which the CPU has (checked just above).
            return unsafe { avx512(kernel) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: `avx2` only enables AVX2, which the CPU has (checked just above).
            return unsafe { avx2(kernel) };
        }
    }
    kernel()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
fn avx512<R>(kernel: impl FnOnce() -> R) -> R {
    kernel()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn avx2<R>(kernel: impl FnOnce() -> R) -> R {
    kernel()
}
