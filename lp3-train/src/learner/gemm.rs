//! The matrix products of the learner: `c += a b` on `matrixmultiply`'s sgemm, with the count
//! of multiply-adds that the learner benchmark reads per phase.

/// A matrix operand of [`gemm`]: its values and the strides of its rows and columns (a
/// transposed view is the same values with the strides swapped).
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    pub values: &'a [f32],
    pub row_stride: usize,
    pub col_stride: usize,
}

impl<'a> View<'a> {
    /// A row-major `[rows, cols]` matrix.
    pub fn rows(values: &'a [f32], cols: usize) -> Self {
        View {
            values,
            row_stride: cols,
            col_stride: 1,
        }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    pub fn transposed(values: &'a [f32], cols: usize) -> Self {
        View {
            values,
            row_stride: 1,
            col_stride: cols,
        }
    }

    /// Whether element `(rows − 1, cols − 1)` lies inside the values.
    fn holds(&self, rows: usize, cols: usize) -> bool {
        rows == 0
            || cols == 0
            || (rows - 1) * self.row_stride + (cols - 1) * self.col_stride < self.values.len()
    }
}

thread_local! {
    /// Multiply-adds of the matrix products this thread has run ([`multiply_adds`]).
    static MULTIPLY_ADDS: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// The multiply-adds of every matrix product ([`gemm`]) run so far on this thread, those of
/// the helper threads [`split_rows`] started from it included: read before and after a piece
/// of work, it gives that work's FLOPs (two per multiply-add), as the learner benchmark does
/// per phase.
pub fn multiply_adds() -> u64 {
    MULTIPLY_ADDS.with(|c| c.get())
}

pub(crate) fn count_multiply_adds(n: u64) {
    MULTIPLY_ADDS.with(|c| c.set(c.get() + n));
}

/// `c += a b` for `a` `[m, k]`, `b` `[k, n]` (any strides) and row-major `c` `[m, n]`, on
/// `matrixmultiply`'s sgemm. Each element of `c` is computed the same way whichever rows or
/// columns of it a call covers, so splitting a product into blocks does not change its bits.
pub(crate) fn gemm(a: View, b: View, c: &mut [f32], [m, k, n]: [usize; 3]) {
    assert!(a.holds(m, k) && b.holds(k, n) && c.len() >= m * n, "sgemm shapes");
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    count_multiply_adds((m * k * n) as u64);
    // SAFETY: every element the strides address lies inside its slice (checked above: the last
    // element of each operand is in bounds and strides are non-negative), and `c` does not
    // alias `a` or `b` (it is borrowed mutably while they are borrowed shared).
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            1.0,
            a.values.as_ptr(),
            a.row_stride as isize,
            a.col_stride as isize,
            b.values.as_ptr(),
            b.row_stride as isize,
            b.col_stride as isize,
            1.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}
