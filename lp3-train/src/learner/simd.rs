//! Element-wise kernels compiled for the CPU they run on. The crate is built for baseline
//! x86-64, whose vectors hold 4 floats (SSE2); most x86-64 CPUs in use also have AVX2 (8
//! floats). [`avx2_dispatch!`] compiles a function's body twice, once as is and once with
//! AVX2 enabled, and picks one at run time. The learner's activations, softmaxes and their
//! derivatives go through it; the matrix products dispatch in [`crate::learner::gemm`], with the same guarantee.
//!
//! Both versions compute the same bits. Rust never contracts `a * b + c` into a fused
//! multiply-add, with or without AVX2, and every reduction in these kernels has a fixed order
//! ([`crate::learner::networks::lane_sum`]) that does not depend on the vector width. Unit tests
//! compare the two versions on the same inputs.

use std::sync::atomic::{AtomicBool, Ordering};

/// Set by [`baseline_only`]: every dispatching function runs its baseline version.
static BASELINE_ONLY: AtomicBool = AtomicBool::new(false);

/// Makes every function defined with [`avx2_dispatch!`] and every matrix product
/// ([`crate::learner::gemm`]) run its baseline version (`true`), the code a CPU without AVX2
/// or FMA runs, or the best the CPU has (`false`, the default), for comparing the two.
/// Process-wide.
pub fn baseline_only(on: bool) {
    BASELINE_ONLY.store(on, Ordering::Relaxed);
}

/// Whether [`baseline_only`] is on.
#[inline(always)]
pub(crate) fn baseline_forced() -> bool {
    BASELINE_ONLY.load(Ordering::Relaxed)
}

/// Whether the AVX2 versions run: the CPU has AVX2 and [`baseline_only`] is off.
#[inline(always)]
pub(crate) fn use_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    if !baseline_forced() {
        return std::arch::is_x86_feature_detected!("avx2");
    }
    false
}

/// The instruction set the dispatching functions run on now: `"avx2"` or `"baseline"`.
pub fn active() -> &'static str {
    if use_avx2() {
        "avx2"
    } else {
        "baseline"
    }
}

/// Defines a function whose body is compiled both for the baseline target and with AVX2
/// enabled, running the AVX2 version where [`use_avx2`] says so. The body must only call
/// `#[inline(always)]` helpers (or generic code the compiler inlines) for them to be
/// vectorized with AVX2 as well; it sees the enclosing module's items, not its locals.
macro_rules! avx2_dispatch {
    ($(#[$meta:meta])* $vis:vis fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[inline(always)]
            fn body($($arg: $ty),*) $(-> $ret)? $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx2")]
                fn with_avx2($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                if $crate::learner::simd::use_avx2() {
                    // SAFETY: the CPU has AVX2 (`use_avx2` checked it).
                    return unsafe { with_avx2($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}
pub(crate) use avx2_dispatch;
