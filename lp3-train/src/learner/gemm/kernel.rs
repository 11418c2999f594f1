//! The kernel of [`super::gemm`]: matrix products whose bits do not depend on the CPU.
//!
//! [`gemm`] computes `c += a b` for `a` `[m, k]`, `b` `[k, n]` (any strides) and row-major `c`
//! `[m, n]`. Every element of `c` is, by definition, the result of this loop:
//!
//! ```text
//! acc = c[i][j]
//! for p in 0, 1, …, k − 1 (in this order):
//!     acc = fma(a[i][p], b[p][j], acc)     // f32::mul_add: a[i][p] · b[p][j] + acc, rounded once
//! c[i][j] = acc
//! ```
//!
//! with IEEE 754 binary32 arithmetic, round to nearest even, no flush of subnormals (the
//! default floating-point environment). Nothing else rounds: there is no separate product, no
//! partial sum kept apart from `acc`, no reassociation. The sequence of operations of one element
//! depends on nothing but `k` and the values involved: not on `m` or `n`, on which rows a call
//! covers (splitting `c` into blocks of rows, over threads or not, gives the same bits), on the
//! blocking of the loops, on the vector width, or on the CPU. Since `acc` starts from `c`,
//! splitting the sum over `p` into consecutive calls (`c += a[:, ..q] b[..q, :]` then
//! `c += a[:, q..] b[q.., :]`) gives the same bits as one call too.
//!
//! Three implementations ([`Path`]) compute exactly that, picked at run time by what the CPU
//! has ([`best`]), or the baseline while [`crate::learner::simd::baseline_only`] is on:
//! - `avx512f`: vectors of 16 columns of `c`, a lane computing one element in the order above
//!   (one `vfmadd` per step `p`, `a[i][p]` broadcast), register-blocked 8 rows × 32 columns
//!   (× 16 for the last columns when they are few), `b` packed into contiguous panels and `a`
//!   too unless its rows are contiguous, so transposed operands run about as fast;
//! - `avx2+fma`: the same with 8-lane vectors, 6 rows × 16 (or 8) columns; [`gemm`] takes it
//!   on AVX-512 CPUs too for products of 8 columns or fewer, where it wastes fewer lanes;
//! - `baseline`: a scalar loop on [`f32::mul_add`], for every other CPU (x86-64 without FMA,
//!   other architectures). The crate is built for baseline x86-64, where `mul_add` is a call of
//!   `fmaf` from Rust's compiler-builtins (linked into the binary, not the C library's, with
//!   Rust 1.95), which
//!   picks the FMA instruction at run time where the CPU has one and a correctly rounded
//!   software version otherwise (slow; `tests/behaviour_lock.rs` checks it gives the same bits).
//!
//! A fused multiply-add is correctly rounded wherever it runs, so the three give the same bits,
//! NaNs aside: which NaN (payload, sign) comes out of an operation on NaNs is not fixed by
//! IEEE 754 and may differ between the paths (a NaN stays a NaN).

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;
use std::sync::atomic::{AtomicU8, Ordering};

/// A matrix operand of [`gemm`]: its values and the strides of its rows and columns (a
/// transposed view is the same values with the strides swapped).
#[derive(Clone, Copy)]
pub struct View<'a> {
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

    /// Whether element `(rows − 1, cols − 1)` lies inside the values (so every element of a
    /// `[rows, cols]` matrix does: strides are not negative), without overflow.
    fn holds(&self, rows: usize, cols: usize) -> bool {
        if rows == 0 || cols == 0 {
            return true;
        }
        let last = (rows - 1)
            .checked_mul(self.row_stride)
            .zip((cols - 1).checked_mul(self.col_stride))
            .and_then(|(r, c)| r.checked_add(c));
        last.is_some_and(|last| last < self.values.len())
    }

    /// Element `(i, j)`.
    #[inline(always)]
    fn at(&self, i: usize, j: usize) -> f32 {
        self.values[i * self.row_stride + j * self.col_stride]
    }
}

/// An implementation of [`gemm`]; all give the same bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Path {
    /// AVX-512F vectors of 16 floats.
    Avx512,
    /// AVX2 and FMA vectors of 8 floats.
    Avx2Fma,
    /// Scalar [`f32::mul_add`].
    Baseline,
}

impl Path {
    /// Every path, fastest first.
    pub const ALL: [Path; 3] = [Path::Avx512, Path::Avx2Fma, Path::Baseline];

    /// Its name, as [`active`] reports it.
    pub fn name(self) -> &'static str {
        match self {
            Path::Avx512 => "avx512f",
            Path::Avx2Fma => "avx2+fma",
            Path::Baseline => "baseline",
        }
    }

    /// Whether this CPU can run it.
    pub fn supported(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Path::Avx512 => is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Path::Avx2Fma => is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma"),
            Path::Baseline => true,
            #[allow(unreachable_patterns)]
            _ => false,
        }
    }
}

/// [`best`]'s choice, `1 +` its index in [`Path::ALL`], or 0 before the first call.
static BEST: AtomicU8 = AtomicU8::new(0);

/// The fastest path this CPU supports, the one [`gemm`] takes unless
/// [`crate::learner::simd::baseline_only`] is on (detected once).
pub fn best() -> Path {
    match BEST.load(Ordering::Relaxed) {
        0 => {
            let index = Path::ALL
                .iter()
                .position(|p| p.supported())
                .unwrap_or(Path::ALL.len() - 1);
            BEST.store(index as u8 + 1, Ordering::Relaxed);
            Path::ALL[index]
        }
        chosen => Path::ALL[(chosen as usize - 1).min(Path::ALL.len() - 1)],
    }
}

/// The path [`gemm`] takes: [`best`], or the baseline while
/// [`crate::learner::simd::baseline_only`] is on.
fn chosen() -> Path {
    if crate::learner::simd::baseline_forced() {
        Path::Baseline
    } else {
        best()
    }
}

/// The name of the path [`gemm`] takes now (for products of more than 8 columns):
/// `"avx512f"`, `"avx2+fma"` or `"baseline"`.
pub fn active() -> &'static str {
    chosen().name()
}

/// `c += a b` for `a` `[m, k]`, `b` `[k, n]` (any strides) and row-major `c` `[m, n]`, element by
/// element as the module documentation defines, on the fastest path the CPU has (the baseline
/// while [`crate::learner::simd::baseline_only`] is on). Each element of
/// `c` is computed the same way whichever rows of it a call covers, so splitting a product into
/// blocks does not change its bits, and neither does the CPU.
///
/// Panics if an operand is too short for its shape.
pub fn gemm(a: View, b: View, c: &mut [f32], mkn: [usize; 3]) {
    let path = match chosen() {
        // 8 columns or fewer fill 8-lane vectors better than 16-lane ones (same bits).
        Path::Avx512 if mkn[2] <= 8 && Path::Avx2Fma.supported() => Path::Avx2Fma,
        path => path,
    };
    gemm_with(path, a, b, c, mkn);
}

/// [`gemm`] on a given path (for tests and benchmarks). Panics if the CPU does not support it
/// ([`Path::supported`]), or if an operand is too short for its shape.
pub fn gemm_with(path: Path, a: View, b: View, c: &mut [f32], [m, k, n]: [usize; 3]) {
    assert!(
        a.holds(m, k) && b.holds(k, n) && m.checked_mul(n).is_some_and(|mn| c.len() >= mn),
        "gemm shapes"
    );
    assert!(
        path.supported(),
        "gemm path {} not supported by this CPU",
        path.name()
    );
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    let c = &mut c[..m * n];
    match path {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX-512F (checked above), and the operands hold their shapes.
        Path::Avx512 => unsafe { x86::gemm_avx512(a, b, c, [m, k, n]) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the CPU has AVX2 and FMA (checked above), and the operands hold their shapes.
        Path::Avx2Fma => unsafe { x86::gemm_avx2(a, b, c, [m, k, n]) },
        _ => scalar(a, b, c, [m, k, n]),
    }
}

/// The baseline path: the definition, on [`f32::mul_add`], in the loop order that reads `b`
/// contiguously. Never compiled with FMA enabled (the crate targets baseline x86-64), so the
/// fused multiply-add is compiler-builtins' `fmaf`, whatever the CPU.
#[inline(never)]
fn scalar(a: View, b: View, c: &mut [f32], [m, k, n]: [usize; 3]) {
    if b.col_stride == 1 || b.row_stride != 1 {
        // Rows of `b` contiguous: for each p in order, one step of every element of a row of c.
        for (i, row) in c.chunks_exact_mut(n).take(m).enumerate() {
            for p in 0..k {
                let x = a.at(i, p);
                let b_row = &b.values[p * b.row_stride..];
                for (j, acc) in row.iter_mut().enumerate() {
                    *acc = x.mul_add(b_row[j * b.col_stride], *acc);
                }
            }
        }
    } else {
        // Columns of `b` contiguous: each element's whole loop over p at once.
        for (i, row) in c.chunks_exact_mut(n).take(m).enumerate() {
            for (j, out) in row.iter_mut().enumerate() {
                let column = &b.values[j * b.col_stride..][..k];
                let mut acc = *out;
                for (p, &y) in column.iter().enumerate() {
                    acc = a.at(i, p).mul_add(y, acc);
                }
                *out = acc;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The vector paths. Both run the same blocked loops ([`blocked`]) around a micro-kernel
    //! ([`Kernel::tile`]) that adds `kc` steps of an `MR × NR` tile of `c`: it loads the tile,
    //! and for each step `p` in order broadcasts `a[i][p]` for each of its rows and fuses it
    //! with the vector of `b[p][j..j + lanes]` (packed) into that row's accumulators, then
    //! stores the tile. A lane holds one element of `c` throughout, so each element goes through exactly
    //! the definition's sequence of fused multiply-adds; the blocking over `p` (`KC` steps per
    //! pass) stores the element and loads it back between passes, which does not change it.

    use super::*;

    /// Steps of `p` per pass over `c` (a packed panel of `a` is `MR × KC`: 8 KiB).
    const KC: usize = 256;
    /// Rows of `a` packed at a time, where it is packed.
    const MC: usize = 128;
    /// Columns of `b` packed at a time (a packed block of `b` is `KC × NC`: 1 MiB, the L2 cache
    /// of the machine it was tuned on, AMD Zen 4).
    const NC: usize = 1024;
    /// Floats of an operand beyond which its rows are prefetched (1 MiB).
    const LARGE: usize = 1 << 18;
    /// The largest tile of a kernel, in floats.
    const TILE: usize = 512;

    /// A micro-kernel: its tile shape and the functions computing a tile, `NR` columns wide or
    /// half that (for the last columns of `c`, when they are few).
    trait Kernel {
        const MR: usize;
        const NR: usize;

        /// Adds `kc` steps to the `MR × NR` tile at `c` (rows `ldc` apart): for each `p < kc`
        /// in order, `c[r][j] = fma(a(r, p), b[p · NR + j], c[r][j])`, `a(r, p)` the float
        /// at `a.start + a.rows[r] + p · a.step`.
        ///
        /// # Safety
        /// The CPU has the kernel's features; `a(r, p)` lies in `a`'s slice for `r < MR`,
        /// `p < kc`; `b` holds `kc · NR` floats, and `c` the whole tile (`(MR − 1) · ldc + NR`
        /// floats), not overlapping `a` or `b`.
        unsafe fn tile(kc: usize, a: &APanel, b: *const f32, c: *mut f32, ldc: usize);

        /// [`Kernel::tile`] with `NR / 2` columns instead of `NR`.
        ///
        /// # Safety
        /// That of [`Kernel::tile`] with `NR / 2` for `NR`.
        unsafe fn narrow(kc: usize, a: &APanel, b: *const f32, c: *mut f32, ldc: usize);
    }

    /// The largest `MR` of a kernel.
    const MAX_MR: usize = 8;

    /// Where a kernel reads `a`: element `(r, p)` of the tile's rows and steps is
    /// `values[start + rows[r] + p · step]` (a packed panel, or `a` itself).
    struct APanel<'a> {
        values: &'a [f32],
        start: usize,
        rows: [usize; MAX_MR],
        step: usize,
    }

    struct Avx512;

    impl Kernel for Avx512 {
        const MR: usize = 8;
        const NR: usize = 32;

        #[inline(always)]
        unsafe fn tile(kc: usize, a: &APanel, b: *const f32, c: *mut f32, ldc: usize) {
            // SAFETY: the caller's contract is `tile_avx512`'s.
            unsafe { tile_avx512::<8, 2>(kc, a, b, c, ldc) }
        }

        #[inline(always)]
        unsafe fn narrow(kc: usize, a: &APanel, b: *const f32, c: *mut f32, ldc: usize) {
            // SAFETY: the caller's contract is `tile_avx512`'s.
            unsafe { tile_avx512::<8, 1>(kc, a, b, c, ldc) }
        }
    }

    struct Avx2;

    impl Kernel for Avx2 {
        const MR: usize = 6;
        const NR: usize = 16;

        #[inline(always)]
        unsafe fn tile(kc: usize, a: &APanel, b: *const f32, c: *mut f32, ldc: usize) {
            // SAFETY: the caller's contract is `tile_avx2`'s.
            unsafe { tile_avx2::<6, 2>(kc, a, b, c, ldc) }
        }

        #[inline(always)]
        unsafe fn narrow(kc: usize, a: &APanel, b: *const f32, c: *mut f32, ldc: usize) {
            // SAFETY: the caller's contract is `tile_avx2`'s.
            unsafe { tile_avx2::<6, 1>(kc, a, b, c, ldc) }
        }
    }

    /// [`gemm_with`] on AVX-512F.
    ///
    /// # Safety
    /// The CPU has AVX-512F; the operands hold their shapes, `m`, `k` and `n` are not 0.
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemm_avx512(a: View, b: View, c: &mut [f32], mkn: [usize; 3]) {
        // SAFETY: the CPU has AVX-512F, `Avx512`'s features (the caller's contract).
        unsafe { blocked::<Avx512>(a, b, c, mkn) }
    }

    /// [`gemm_with`] on AVX2 and FMA.
    ///
    /// # Safety
    /// The CPU has AVX2 and FMA; the operands hold their shapes, `m`, `k` and `n` are not 0.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemm_avx2(a: View, b: View, c: &mut [f32], mkn: [usize; 3]) {
        // SAFETY: the CPU has AVX2 and FMA, `Avx2`'s features (the caller's contract).
        unsafe { blocked::<Avx2>(a, b, c, mkn) }
    }

    /// A zeroed buffer of `len` floats starting on a 64-byte boundary (where the allocator
    /// allows: only speed depends on it).
    struct Aligned {
        buffer: Vec<f32>,
        start: usize,
    }

    impl Aligned {
        fn new(len: usize) -> Self {
            let buffer = vec![0.0f32; len + 16];
            let start = buffer.as_ptr().align_offset(64).min(16);
            Aligned { buffer, start }
        }

        /// Its first `len` floats.
        fn get(&mut self, len: usize) -> &mut [f32] {
            &mut self.buffer[self.start..][..len]
        }
    }

    /// A tile of `c` on the stack, for the kernels at the edges of `c`.
    #[repr(C, align(64))]
    struct Tile([f32; TILE]);

    /// The panels of `nc` columns, `nr` at a time: the first column of each, its width in `c`
    /// and its width packed, `nr`, or `nr / 2` for a last panel of `nr / 2` columns or fewer.
    /// Panel `q` starts at `q · kc · nr` in the packed `b` (only the last may be narrow).
    fn panels(nc: usize, nr: usize) -> impl Iterator<Item = [usize; 3]> {
        (0..nc.div_ceil(nr)).map(move |q| {
            let width = nr.min(nc - q * nr);
            [q * nr, width, if width <= nr / 2 { nr / 2 } else { nr }]
        })
    }

    /// The blocked loops of the vector paths on kernel `K`: for each block of `NC` columns,
    /// each pass of `KC` steps of `p` (in order), pack that block of `b` into [`panels`] of
    /// `NR` columns (`[p][column]`); for each block of `MC` rows, pack that block of `a` into
    /// panels of `MR` rows (`[p][row]`) unless its rows are contiguous (then the kernel reads
    /// them in place), and run the kernel on every tile, row panel by row panel (the panel of
    /// `a` stays in the L1 cache, the panels of `b` come from L2, and `c` is walked row by
    /// row). Panels at the edges are padded with zeros (rows past `m` of `a` read in place
    /// repeat its last row), and their tiles run on a copy of the part of `c` they cover, the
    /// lanes past its edges discarded.
    ///
    /// # Safety
    /// The CPU has `K`'s features; the operands hold their shapes (`c` holds `m · n` floats),
    /// `m`, `k` and `n` are not 0.
    #[inline(always)]
    unsafe fn blocked<K: Kernel>(a: View, b: View, c: &mut [f32], [m, k, n]: [usize; 3]) {
        const { assert!(K::MR <= MAX_MR && K::MR * K::NR <= TILE && K::NR % 16 == 0) };
        let (mr, nr) = (K::MR, K::NR);
        let kc_max = KC.min(k);
        let mut b_pack = Aligned::new(kc_max * NC.min(n).next_multiple_of(nr));
        // `a` with unit column stride is read in place, its rows as they are (packing would cost
        // about as much as the product where `n` is small); any other is packed.
        let direct = a.col_stride == 1;
        let mut a_pack = Aligned::new(if direct {
            0
        } else {
            kc_max * MC.min(m).next_multiple_of(mr)
        });
        // Where `c` (`a` read in place) is larger than the L2 cache, its next rows are likely
        // not in the cache.
        let prefetch_c = m * n >= LARGE;
        let prefetch_a = direct && m * k >= LARGE;
        let mut tile = Tile([0.0; TILE]);
        for jc in (0..n).step_by(NC) {
            let nc = NC.min(n - jc);
            for pc in (0..k).step_by(KC) {
                let kc = KC.min(k - pc);
                let b_pack = b_pack.get(kc * nc.next_multiple_of(nr));
                pack_b(b, [pc, kc], [jc, nc], nr, b_pack);
                for ic in (0..m).step_by(MC) {
                    let mc = MC.min(m - ic);
                    let a_pack = a_pack.get(if direct { 0 } else { kc * mc.next_multiple_of(mr) });
                    if !direct {
                        pack_a(a, [ic, mc], [pc, kc], mr, a_pack);
                    }
                    for ir in 0..mc.div_ceil(mr) {
                        let (i, height) = (ic + ir * mr, mr.min(mc - ir * mr));
                        // The rows of `c` (and of `a`, read in place) of the next panel, to be in
                        // the cache when it runs: walked a few lines per row, they are streams
                        // too short for the hardware prefetchers.
                        for next in i + mr..m.min(i + 2 * mr) {
                            if prefetch_c {
                                prefetch(&c[next * n + jc..][..nc]);
                            }
                            if prefetch_a {
                                prefetch(&a.values[next * a.row_stride + pc..][..kc]);
                            }
                        }
                        let mut rows = [0; MAX_MR];
                        let a_panel = if direct {
                            // Rows past `m` read row `m − 1` instead (their results are not
                            // stored): every `a(r, p)` is element `(i + r, pc + p)` of `a` or
                            // of its last row, inside `a`.
                            for (r, row) in rows.iter_mut().enumerate().take(mr) {
                                *row = (i + r.min(height - 1)) * a.row_stride;
                            }
                            APanel {
                                values: a.values,
                                start: pc * a.col_stride,
                                rows,
                                step: a.col_stride,
                            }
                        } else {
                            for (r, row) in rows.iter_mut().enumerate() {
                                *row = r;
                            }
                            APanel {
                                values: a_pack,
                                start: ir * kc * mr,
                                rows,
                                step: mr,
                            }
                        };
                        for [j, width, panel_nr] in panels(nc, nr) {
                            let b_panel = &b_pack[j * kc..][..kc * panel_nr];
                            let at = [i, jc + j, n];
                            // SAFETY: the CPU has `K`'s features (the caller's contract), every
                            // `a(r, p)` lies in `a_panel`'s values, `b_panel` holds
                            // `kc · panel_nr` floats.
                            unsafe { tile_at::<K>(kc, &a_panel, b_panel, c, at, [height, width], &mut tile) }
                        }
                    }
                }
            }
        }
    }

    /// Asks for the cache lines of `values` to be brought into the cache.
    #[inline(always)]
    fn prefetch(values: &[f32]) {
        for line in values.chunks(16) {
            // SAFETY: a prefetch reads nothing the program sees and never faults (and
            // `line` is a live slice anyway).
            unsafe { _mm_prefetch::<_MM_HINT_T0>(line.as_ptr().cast()) };
        }
        if let Some(last) = values.last() {
            // SAFETY: as above (the last line, which `chunks` misses where `values` does not
            // start on a line).
            unsafe { _mm_prefetch::<_MM_HINT_T0>((last as *const f32).cast()) };
        }
    }

    /// Runs the kernel (`NR` wide, or [`Kernel::narrow`] if `b_panel` holds `kc · NR / 2`
    /// floats) on the tile of `c` at row `i`, column `j` (`c` has `n` columns), `height` rows
    /// and `width` columns of which lie in `c`.
    ///
    /// # Safety
    /// The CPU has `K`'s features; `a_panel` holds `kc · MR` floats, `b_panel` `kc · NR` or
    /// `kc · NR / 2`; the `height × width` block at `(i, j)` lies in `c`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    unsafe fn tile_at<K: Kernel>(
        kc: usize,
        a_panel: &APanel,
        b_panel: &[f32],
        c: &mut [f32],
        [i, j, n]: [usize; 3],
        [height, width]: [usize; 2],
        tile: &mut Tile,
    ) {
        let narrow = b_panel.len() < kc * K::NR;
        let nr = if narrow { K::NR / 2 } else { K::NR };
        let run = |c: *mut f32, ldc: usize| {
            let (a, b) = (a_panel, b_panel.as_ptr());
            if narrow {
                // SAFETY: the CPU has `K`'s features, the panels hold `kc · MR` and
                // `kc · NR / 2` floats (the caller's contract), `c` the tile (below).
                unsafe { K::narrow(kc, a, b, c, ldc) }
            } else {
                // SAFETY: as above, with `kc · NR` floats in `b_panel`.
                unsafe { K::tile(kc, a, b, c, ldc) }
            }
        };
        let at = i * n + j;
        if height == K::MR && width == nr {
            // The tile's last element, `(i + MR − 1) · n + j + nr − 1`, lies in `c`, which is
            // borrowed mutably.
            run(c[at..].as_mut_ptr(), n);
        } else {
            for r in 0..height {
                let row = &c[at + r * n..][..width];
                tile.0[r * nr..][..width].copy_from_slice(row);
            }
            // On the stack, `nr` floats a row, `MR · NR ≤ TILE` floats in all (asserted in
            // `blocked`).
            run(tile.0.as_mut_ptr(), nr);
            for r in 0..height {
                let row = &mut c[at + r * n..][..width];
                row.copy_from_slice(&tile.0[r * nr..][..width]);
            }
        }
    }

    /// Packs `b[p0 .. p0 + kc][j0 .. j0 + nc]` into [`panels`] of `nr` columns (or `nr / 2`),
    /// each `kc` rows of its width, the columns past `nc` zero.
    #[inline(always)]
    fn pack_b(b: View, [p0, kc]: [usize; 2], [j0, nc]: [usize; 2], nr: usize, out: &mut [f32]) {
        if b.col_stride == 1 {
            // Row by row of `b`, each read once from start to end.
            for p in 0..kc {
                let source = &b.values[(p0 + p) * b.row_stride + j0..][..nc];
                for [j, width, panel_nr] in panels(nc, nr) {
                    let row = &mut out[j * kc + p * panel_nr..][..panel_nr];
                    if width == nr {
                        // (A copy of a constant size, once inlined.)
                        row[..nr].copy_from_slice(&source[j..][..nr]);
                    } else {
                        row[..width].copy_from_slice(&source[j..][..width]);
                        row[width..].fill(0.0);
                    }
                }
            }
        } else if b.row_stride == 1 {
            // Column by column of `b`.
            for [j, width, panel_nr] in panels(nc, nr) {
                let panel = &mut out[j * kc..][..kc * panel_nr];
                for jj in 0..width {
                    let column = &b.values[p0 + (j0 + j + jj) * b.col_stride..][..kc];
                    for (p, &x) in column.iter().enumerate() {
                        panel[p * panel_nr + jj] = x;
                    }
                }
                for row in panel.chunks_exact_mut(panel_nr) {
                    row[width..].fill(0.0);
                }
            }
        } else {
            for [j, width, panel_nr] in panels(nc, nr) {
                let panel = &mut out[j * kc..][..kc * panel_nr];
                for (p, row) in panel.chunks_exact_mut(panel_nr).enumerate() {
                    for (jj, x) in row.iter_mut().enumerate() {
                        *x = if jj < width {
                            b.at(p0 + p, j0 + j + jj)
                        } else {
                            0.0
                        };
                    }
                }
            }
        }
    }

    /// Packs `a[i0 .. i0 + mc][p0 .. p0 + kc]` into panels of `mr` rows, each `kc` columns of
    /// `mr` floats, the rows past `mc` zero.
    #[inline(always)]
    fn pack_a(a: View, [i0, mc]: [usize; 2], [p0, kc]: [usize; 2], mr: usize, out: &mut [f32]) {
        if a.row_stride == 1 {
            // Columns of `a` read from start to end, 16 at a time: the panel they go into
            // changes every `mr` floats, and panels `kc · mr` floats apart (often a multiple of
            // 4 KiB) would compete for the same cache sets if it changed every column.
            const STEPS: usize = 16;
            for p in (0..kc).step_by(STEPS) {
                let steps = STEPS.min(kc - p);
                for (ir, panel) in out.chunks_exact_mut(kc * mr).enumerate() {
                    let height = mr.min(mc - ir * mr);
                    for (q, column) in panel[p * mr..][..steps * mr].chunks_exact_mut(mr).enumerate() {
                        let source = &a.values[i0 + ir * mr + (p0 + p + q) * a.col_stride..][..height];
                        if height == mr {
                            column.copy_from_slice(&source[..mr]);
                        } else {
                            column[..height].copy_from_slice(source);
                            column[height..].fill(0.0);
                        }
                    }
                }
            }
        } else {
            for (ir, panel) in out.chunks_exact_mut(kc * mr).enumerate() {
                let i = i0 + ir * mr;
                let height = mr.min(mc - ir * mr);
                for (p, column) in panel.chunks_exact_mut(mr).enumerate() {
                    for (ii, x) in column.iter_mut().enumerate() {
                        *x = if ii < height { a.at(i + ii, p0 + p) } else { 0.0 };
                    }
                }
            }
        }
    }

    /// Pointers to `a(r, 0)` for `r < MR`, and the step of `p`.
    ///
    /// # Safety
    /// `a(r, 0)` lies in `a`'s slice for `r < MR`.
    #[inline(always)]
    unsafe fn a_rows<const MR: usize>(a: &APanel) -> ([*const f32; MR], usize) {
        let mut rows = [a.values.as_ptr(); MR];
        for (row, &offset) in rows.iter_mut().zip(&a.rows) {
            // SAFETY: in bounds (the caller's contract).
            *row = unsafe { row.add(a.start + offset) };
        }
        (rows, a.step)
    }

    /// [`Kernel::tile`] on AVX-512F: `MR` rows of `NV` vectors of 16 floats.
    ///
    /// # Safety
    /// That of [`Kernel::tile`] with `MR` and `NR = 16 · NV`, the CPU having AVX-512F.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn tile_avx512<const MR: usize, const NV: usize>(
        kc: usize,
        a: &APanel,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
    ) {
        let (rows, step) = a_rows::<MR>(a);
        let mut acc = [[_mm512_setzero_ps(); NV]; MR];
        for (r, row) in acc.iter_mut().enumerate() {
            for (v, x) in row.iter_mut().enumerate() {
                // SAFETY: row `r < MR`, floats `16 v .. 16 v + 16 ≤ NR` of the tile.
                *x = unsafe { _mm512_loadu_ps(c.add(r * ldc + 16 * v)) };
            }
        }
        for p in 0..kc {
            let mut y = [_mm512_setzero_ps(); NV];
            for (v, y) in y.iter_mut().enumerate() {
                // SAFETY: `p < kc`: floats `p · NR + 16 v ..` + 16 of `b`'s `kc · NR`, aligned.
                *y = unsafe { _mm512_loadu_ps(b.add(p * 16 * NV + 16 * v)) };
            }
            for (row, &a) in acc.iter_mut().zip(&rows) {
                // SAFETY: `p < kc`, `r < MR`: `a(r, p)`, in `a`'s slice.
                let x = _mm512_set1_ps(unsafe { *a.add(p * step) });
                for (acc, &y) in row.iter_mut().zip(&y) {
                    *acc = _mm512_fmadd_ps(x, y, *acc);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &x) in row.iter().enumerate() {
                // SAFETY: as the loads above.
                unsafe { _mm512_storeu_ps(c.add(r * ldc + 16 * v), x) };
            }
        }
    }

    /// [`Kernel::tile`] on AVX2 and FMA: `MR` rows of `NV` vectors of 8 floats.
    ///
    /// # Safety
    /// That of [`Kernel::tile`] with `MR` and `NR = 8 · NV`, the CPU having AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn tile_avx2<const MR: usize, const NV: usize>(
        kc: usize,
        a: &APanel,
        b: *const f32,
        c: *mut f32,
        ldc: usize,
    ) {
        let (rows, step) = a_rows::<MR>(a);
        let mut acc = [[_mm256_setzero_ps(); NV]; MR];
        for (r, row) in acc.iter_mut().enumerate() {
            for (v, x) in row.iter_mut().enumerate() {
                // SAFETY: row `r < MR`, floats `8 v .. 8 v + 8 ≤ NR` of the tile.
                *x = unsafe { _mm256_loadu_ps(c.add(r * ldc + 8 * v)) };
            }
        }
        for p in 0..kc {
            let mut y = [_mm256_setzero_ps(); NV];
            for (v, y) in y.iter_mut().enumerate() {
                // SAFETY: `p < kc`: floats `p · NR + 8 v ..` + 8 of `b`'s `kc · NR`, aligned.
                *y = unsafe { _mm256_loadu_ps(b.add(p * 8 * NV + 8 * v)) };
            }
            for (row, &a) in acc.iter_mut().zip(&rows) {
                // SAFETY: `p < kc`, `r < MR`: `a(r, p)`, in `a`'s slice.
                let x = _mm256_set1_ps(unsafe { *a.add(p * step) });
                for (acc, &y) in row.iter_mut().zip(&y) {
                    *acc = _mm256_fmadd_ps(x, y, *acc);
                }
            }
        }
        for (r, row) in acc.iter().enumerate() {
            for (v, &x) in row.iter().enumerate() {
                // SAFETY: as the loads above.
                unsafe { _mm256_storeu_ps(c.add(r * ldc + 8 * v), x) };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The definition: each element's fused multiply-adds in order of `p`.
    fn reference(a: View, b: View, c: &mut [f32], [m, k, n]: [usize; 3]) {
        for i in 0..m {
            for j in 0..n {
                let mut acc = c[i * n + j];
                for p in 0..k {
                    acc = a.at(i, p).mul_add(b.at(p, j), acc);
                }
                c[i * n + j] = acc;
            }
        }
    }

    /// A xorshift generator.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            self.0
        }

        fn below(&mut self, n: usize) -> usize {
            (self.next() % n as u64) as usize
        }

        /// A value in about ±4 with its low bits all used (products round).
        fn value(&mut self) -> f32 {
            (self.next() >> 40) as f32 / (1u64 << 22) as f32 - 2.0
        }

        fn values(&mut self, len: usize) -> Vec<f32> {
            (0..len).map(|_| self.value()).collect()
        }
    }

    /// An operand `[rows, cols]`: row-major or the transpose of a row-major `[cols, rows]`, with
    /// a few extra floats between rows (columns) sometimes.
    fn operand(rng: &mut Rng, rows: usize, cols: usize, transposed: bool) -> (Vec<f32>, usize, usize) {
        let pad = if rng.below(3) == 0 { rng.below(5) } else { 0 };
        if transposed {
            let stride = rows + pad;
            (rng.values(stride * cols), 1, stride)
        } else {
            let stride = cols + pad;
            (rng.values(stride * rows), stride, 1)
        }
    }

    fn bits(x: &[f32]) -> Vec<u32> {
        x.iter().map(|x| x.to_bits()).collect()
    }

    /// Every path the CPU has gives the reference's bits on `[m, k, n]`, whole and split into
    /// blocks of rows or of steps.
    fn check(rng: &mut Rng, [m, k, n]: [usize; 3], [ta, tb]: [bool; 2]) {
        let (a_values, ars, acs) = operand(rng, m, k, ta);
        let (b_values, brs, bcs) = operand(rng, k, n, tb);
        let a = View {
            values: &a_values,
            row_stride: ars,
            col_stride: acs,
        };
        let b = View {
            values: &b_values,
            row_stride: brs,
            col_stride: bcs,
        };
        let c0 = rng.values(m * n);
        let mut expected = c0.clone();
        reference(a, b, &mut expected, [m, k, n]);
        let mut c = c0.clone();
        gemm(a, b, &mut c, [m, k, n]);
        assert_eq!(bits(&c), bits(&expected), "gemm {m}x{k}x{n} transposed {ta} {tb}");
        for path in Path::ALL.into_iter().filter(|p| p.supported()) {
            let shape = format!("{} {m}x{k}x{n} transposed {ta} {tb}", path.name());
            let mut c = c0.clone();
            gemm_with(path, a, b, &mut c, [m, k, n]);
            assert_eq!(bits(&c), bits(&expected), "{shape}");
            // Blocks of rows, as `split_rows` makes them.
            if m > 1 {
                let block = 1 + rng.below(m - 1);
                let mut c = c0.clone();
                for (t, rows) in c.chunks_mut(block * n.max(1)).enumerate() {
                    let len = rows.len().checked_div(n).unwrap_or(0);
                    let a = View {
                        values: a.values.get(t * block * ars..).unwrap_or(&[]),
                        ..a
                    };
                    gemm_with(path, a, b, rows, [len, k, n]);
                }
                assert_eq!(bits(&c), bits(&expected), "{shape} rows by {block}");
            }
            // Two passes over the steps.
            if k > 1 {
                let q = 1 + rng.below(k - 1);
                let mut c = c0.clone();
                gemm_with(path, a, b, &mut c, [m, q, n]);
                let a = View {
                    values: a.values.get(q * acs..).unwrap_or(&[]),
                    ..a
                };
                let b = View {
                    values: b.values.get(q * brs..).unwrap_or(&[]),
                    ..b
                };
                gemm_with(path, a, b, &mut c, [m, k - q, n]);
                assert_eq!(bits(&c), bits(&expected), "{shape} steps split at {q}");
            }
        }
    }

    #[test]
    fn paths_match_the_definition_on_random_shapes() {
        let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
        for _ in 0..400 {
            let shape = [rng.below(71), rng.below(71), rng.below(71)];
            let layout = [rng.below(2) == 1, rng.below(2) == 1];
            check(&mut rng, shape, layout);
        }
    }

    #[test]
    fn paths_match_the_definition_on_edge_shapes() {
        let mut rng = Rng(12345);
        let sizes = [
            0, 1, 2, 5, 6, 7, 8, 9, 15, 16, 17, 31, 32, 33, 47, 48, 49, 63, 64, 65, 70,
        ];
        for &m in &sizes {
            for &n in &sizes {
                let k = sizes[rng.below(sizes.len())];
                let layout = [rng.below(2) == 1, rng.below(2) == 1];
                check(&mut rng, [m, k, n], layout);
            }
        }
    }

    #[test]
    fn paths_match_the_definition_on_large_shapes() {
        let mut rng = Rng(777);
        for shape in [[256, 512, 128], [130, 600, 70], [40, 9, 2100], [300, 3, 4]] {
            for layout in [[false, false], [true, false], [false, true], [true, true]] {
                check(&mut rng, shape, layout);
            }
        }
    }

    #[test]
    fn general_strides_and_subnormals() {
        // Strides neither 1 (every other element of a bigger matrix), and values whose
        // products are subnormal or overflow.
        let mut rng = Rng(99);
        let [m, k, n] = [13, 21, 37];
        let a_values: Vec<f32> = (0..2 * m * 2 * k).map(|_| rng.value() * 1e-20).collect();
        let b_values: Vec<f32> = (0..3 * k * n).map(|_| rng.value() * 1e-19).collect();
        let a = View {
            values: &a_values,
            row_stride: 4 * k,
            col_stride: 2,
        };
        let b = View {
            values: &b_values,
            row_stride: 3,
            col_stride: 3 * k,
        };
        let c0: Vec<f32> = (0..m * n).map(|_| rng.value() * 1e-38).collect();
        let mut expected = c0.clone();
        reference(a, b, &mut expected, [m, k, n]);
        for path in Path::ALL.into_iter().filter(|p| p.supported()) {
            let mut c = c0.clone();
            gemm_with(path, a, b, &mut c, [m, k, n]);
            assert_eq!(bits(&c), bits(&expected), "{}", path.name());
        }
        let huge = vec![3e38f32; 4];
        for path in Path::ALL.into_iter().filter(|p| p.supported()) {
            let mut c = vec![1.0; 4];
            gemm_with(
                path,
                View::rows(&huge, 2),
                View::rows(&huge, 2),
                &mut c,
                [2, 2, 2],
            );
            assert!(c.iter().all(|x| *x == f32::INFINITY), "{}", path.name());
        }
    }

    #[test]
    fn empty_shapes_leave_c_alone() {
        let mut c = vec![1.5; 6];
        for path in Path::ALL.into_iter().filter(|p| p.supported()) {
            gemm_with(path, View::rows(&[], 0), View::rows(&[], 3), &mut c, [2, 0, 3]);
            gemm_with(path, View::rows(&[], 0), View::rows(&[], 0), &mut c, [0, 0, 0]);
        }
        assert!(c.iter().all(|x| *x == 1.5));
    }

    #[test]
    #[should_panic(expected = "gemm shapes")]
    fn short_operands_panic() {
        let mut c = vec![0.0; 4];
        gemm(
            View::rows(&[1.0; 3], 2),
            View::rows(&[1.0; 4], 2),
            &mut c,
            [2, 2, 2],
        );
    }

    #[test]
    #[should_panic(expected = "gemm shapes")]
    fn overflowing_strides_panic() {
        let mut c = vec![0.0; 4];
        let a = View {
            values: &[1.0; 4],
            row_stride: usize::MAX,
            col_stride: 1,
        };
        gemm(a, View::rows(&[1.0; 4], 2), &mut c, [2, 2, 2]);
    }

    #[test]
    fn best_is_supported_and_cached() {
        let path = best();
        assert!(path.supported());
        assert_eq!(best(), path);
        assert_eq!(active(), path.name());
    }
}
