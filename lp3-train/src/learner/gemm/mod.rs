//! The learner's matrix products: `c += a b` on [`kernel`], whose bits do not depend on the
//! CPU (fused multiply-adds in a fixed order, `kernel`'s documentation), with the count of
//! multiply-adds that the learner benchmark reads per phase.

pub mod kernel;

pub use kernel::View;

thread_local! {
    /// Multiply-adds of the matrix products this thread has run ([`multiply_adds`]).
    static MULTIPLY_ADDS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// The multiply-adds of every matrix product ([`gemm`]) run so far on this thread, those of
/// the helper threads that `networks::split_rows` started from it included: read before and
/// after a piece of work, it gives that work's FLOPs (two per multiply-add), as the learner
/// benchmark does per phase.
pub fn multiply_adds() -> u64 {
    MULTIPLY_ADDS.with(|c| c.get())
}

pub(crate) fn count_multiply_adds(n: u64) {
    MULTIPLY_ADDS.with(|c| c.set(c.get() + n));
}

/// `c += a b` for `a` `[m, k]`, `b` `[k, n]` (any strides) and row-major `c` `[m, n]`
/// ([`kernel::gemm`]), counted. Each element of `c` is computed the same way whichever rows or
/// columns of it a call covers and whatever the CPU, so splitting a product into blocks does
/// not change its bits.
pub(crate) fn gemm(a: View, b: View, c: &mut [f32], [m, k, n]: [usize; 3]) {
    count_multiply_adds((m * k * n) as u64);
    kernel::gemm(a, b, c, [m, k, n]);
}
