//! The linear layer on a hard-float bare-metal Arm core (Cortex-M4F and later: FPv4-SP with
//! 32 single-precision registers), in assembly.
//!
//! The outputs are cut into blocks of 8, then one block each of 4, 2 and 1 for the rest. A
//! block's accumulators stay in `s16`… across all inputs, and each input's weights
//! `W[i][j..j+w]` (contiguous in the input-major layout) are read with one `vldmia`. Two inputs
//! are taken per loop turn: for a block of 8 a turn is 23 instructions for 16
//! multiply-accumulates (the input pair, two weight rows and their two pointer steps, 16
//! `vmla`, the loop's count and branch). The compiler's code for the same loop loads every
//! weight with its own `vldr` and measured 2.78 instructions per MAC.
//!
//! `vmla.f32` is the *non-fused* multiply-accumulate: the product is rounded to f32, then added
//! and rounded again, exactly `acc + x * w` in Rust. Each output's additions run for `i`
//! ascending from the value already in `out` (the bias), so the result is the bit pattern
//! the portable kernel gives on every other target; the cross-target tests compare the two.
//!
//! Binary16 rows are read as whole words and widened with `vcvtb`/`vcvtt`. With an odd output
//! count every other row starts half a word off; that row's words are read from the half
//! before it, and the conversions take each weight from the other half of its word.
//!
//! This is the runtime's only `unsafe`: the blocks below read memory through raw pointers,
//! whose bounds [`linear`] and [`linear_f16`] check first.

use core::arch::asm;

/// One block of `$w` outputs: `acc[c] += Σ_i x_i w[i * n + c]` for `c < $w`, `i` ascending.
/// `$accs`, `$row0`, `$row1` are the register lists of the accumulators and of the two weight
/// rows of a loop turn; `$cvt0` / `$cvt1` widen binary16 rows in place (none for `f32` rows);
/// `$mla0` / `$mla1` multiply the rows by `s0` / `s1`. The pointer steps from the first row of
/// a turn to the second by `strides.0` bytes and from there to the next turn's first row by
/// `strides.1` (both the row stride, except for binary16 rows of an odd width).
macro_rules! block {
    ($name:ident, $w:literal, $accs:literal, $row0:literal, $row1:literal,
     [$($cvt0:literal),*], [$($cvt1:literal),*],
     [$($mla0:literal),+], [$($mla1:literal),+]) => {
        /// # Safety
        /// `acc` is valid for reads and writes of the block's outputs, `x` for reads of
        /// `2 * pairs + odd` values, and `w` for reads of the words the register lists name at
        /// every row the strides reach; all 4-byte aligned.
        #[inline(always)]
        unsafe fn $name(acc: *mut f32, x: *const f32, w: *const f32, pairs: usize, odd: usize, strides: (u32, u32)) {
            // SAFETY: the caller's contract above; the clobbered registers are declared,
            // including the callee-saved `s16`–`s31`, which the compiler saves; the stack is
            // not touched.
            unsafe {
                asm!(
                    concat!("vldmia {acc}, ", $accs),
                    "cmp {pairs}, #0",
                    "beq 3f",
                    "2:",
                    "vldmia {x}!, {{s0-s1}}",
                    concat!("vldmia {w}, ", $row0),
                    "add {w}, {w}, {stride0}",
                    concat!("vldmia {w}, ", $row1),
                    "add {w}, {w}, {stride1}",
                    $($cvt0,)*
                    $($cvt1,)*
                    $($mla0,)+
                    $($mla1,)+
                    "subs {pairs}, {pairs}, #1",
                    "bne 2b",
                    "3:",
                    "cmp {odd}, #0",
                    "beq 4f",
                    "vldmia {x}, {{s0}}",
                    concat!("vldmia {w}, ", $row0),
                    $($cvt0,)*
                    $($mla0,)+
                    "4:",
                    concat!("vstmia {acc}, ", $accs),
                    acc = in(reg) acc,
                    x = inout(reg) x => _,
                    w = inout(reg) w => _,
                    pairs = inout(reg) pairs => _,
                    odd = in(reg) odd,
                    stride0 = in(reg) strides.0,
                    stride1 = in(reg) strides.1,
                    out("s0") _, out("s1") _,
                    out("s8") _, out("s9") _, out("s10") _, out("s11") _,
                    out("s12") _, out("s13") _, out("s14") _, out("s15") _,
                    out("s16") _, out("s17") _, out("s18") _, out("s19") _,
                    out("s20") _, out("s21") _, out("s22") _, out("s23") _,
                    out("s24") _, out("s25") _, out("s26") _, out("s27") _,
                    out("s28") _, out("s29") _, out("s30") _, out("s31") _,
                    options(nostack),
                );
            }
        }
    };
}

block!(
    block8,
    8,
    "{{s16-s23}}",
    "{{s8-s15}}",
    "{{s24-s31}}",
    [],
    [],
    [
        "vmla.f32 s16, s8, s0",
        "vmla.f32 s17, s9, s0",
        "vmla.f32 s18, s10, s0",
        "vmla.f32 s19, s11, s0",
        "vmla.f32 s20, s12, s0",
        "vmla.f32 s21, s13, s0",
        "vmla.f32 s22, s14, s0",
        "vmla.f32 s23, s15, s0"
    ],
    [
        "vmla.f32 s16, s24, s1",
        "vmla.f32 s17, s25, s1",
        "vmla.f32 s18, s26, s1",
        "vmla.f32 s19, s27, s1",
        "vmla.f32 s20, s28, s1",
        "vmla.f32 s21, s29, s1",
        "vmla.f32 s22, s30, s1",
        "vmla.f32 s23, s31, s1"
    ]
);
block!(
    block4,
    4,
    "{{s16-s19}}",
    "{{s8-s11}}",
    "{{s24-s27}}",
    [],
    [],
    [
        "vmla.f32 s16, s8, s0",
        "vmla.f32 s17, s9, s0",
        "vmla.f32 s18, s10, s0",
        "vmla.f32 s19, s11, s0"
    ],
    [
        "vmla.f32 s16, s24, s1",
        "vmla.f32 s17, s25, s1",
        "vmla.f32 s18, s26, s1",
        "vmla.f32 s19, s27, s1"
    ]
);
block!(
    block2,
    2,
    "{{s16-s17}}",
    "{{s8-s9}}",
    "{{s24-s25}}",
    [],
    [],
    ["vmla.f32 s16, s8, s0", "vmla.f32 s17, s9, s0"],
    ["vmla.f32 s16, s24, s1", "vmla.f32 s17, s25, s1"]
);
block!(
    block1,
    1,
    "{{s16}}",
    "{{s8}}",
    "{{s24}}",
    [],
    [],
    ["vmla.f32 s16, s8, s0"],
    ["vmla.f32 s16, s24, s1"]
);
block!(
    half8,
    8,
    "{{s16-s23}}",
    "{{s8-s11}}",
    "{{s24-s27}}",
    [
        "vcvtt.f32.f16 s12, s8",
        "vcvtb.f32.f16 s8, s8",
        "vcvtt.f32.f16 s13, s9",
        "vcvtb.f32.f16 s9, s9",
        "vcvtt.f32.f16 s14, s10",
        "vcvtb.f32.f16 s10, s10",
        "vcvtt.f32.f16 s15, s11",
        "vcvtb.f32.f16 s11, s11"
    ],
    [
        "vcvtt.f32.f16 s28, s24",
        "vcvtb.f32.f16 s24, s24",
        "vcvtt.f32.f16 s29, s25",
        "vcvtb.f32.f16 s25, s25",
        "vcvtt.f32.f16 s30, s26",
        "vcvtb.f32.f16 s26, s26",
        "vcvtt.f32.f16 s31, s27",
        "vcvtb.f32.f16 s27, s27"
    ],
    [
        "vmla.f32 s16, s8, s0",
        "vmla.f32 s17, s12, s0",
        "vmla.f32 s18, s9, s0",
        "vmla.f32 s19, s13, s0",
        "vmla.f32 s20, s10, s0",
        "vmla.f32 s21, s14, s0",
        "vmla.f32 s22, s11, s0",
        "vmla.f32 s23, s15, s0"
    ],
    [
        "vmla.f32 s16, s24, s1",
        "vmla.f32 s17, s28, s1",
        "vmla.f32 s18, s25, s1",
        "vmla.f32 s19, s29, s1",
        "vmla.f32 s20, s26, s1",
        "vmla.f32 s21, s30, s1",
        "vmla.f32 s22, s27, s1",
        "vmla.f32 s23, s31, s1"
    ]
);
block!(
    half4,
    4,
    "{{s16-s19}}",
    "{{s8-s9}}",
    "{{s24-s25}}",
    [
        "vcvtt.f32.f16 s12, s8",
        "vcvtb.f32.f16 s8, s8",
        "vcvtt.f32.f16 s13, s9",
        "vcvtb.f32.f16 s9, s9"
    ],
    [
        "vcvtt.f32.f16 s28, s24",
        "vcvtb.f32.f16 s24, s24",
        "vcvtt.f32.f16 s29, s25",
        "vcvtb.f32.f16 s25, s25"
    ],
    [
        "vmla.f32 s16, s8, s0",
        "vmla.f32 s17, s12, s0",
        "vmla.f32 s18, s9, s0",
        "vmla.f32 s19, s13, s0"
    ],
    [
        "vmla.f32 s16, s24, s1",
        "vmla.f32 s17, s28, s1",
        "vmla.f32 s18, s25, s1",
        "vmla.f32 s19, s29, s1"
    ]
);
block!(
    half2,
    2,
    "{{s16-s17}}",
    "{{s8}}",
    "{{s24}}",
    ["vcvtt.f32.f16 s12, s8", "vcvtb.f32.f16 s8, s8"],
    ["vcvtt.f32.f16 s28, s24", "vcvtb.f32.f16 s24, s24"],
    ["vmla.f32 s16, s8, s0", "vmla.f32 s17, s12, s0"],
    ["vmla.f32 s16, s24, s1", "vmla.f32 s17, s28, s1"]
);

block!(
    oddhalf8,
    8,
    "{{s16-s23}}",
    "{{s8-s11}}",
    "{{s24-s28}}",
    [
        "vcvtt.f32.f16 s12, s8",
        "vcvtb.f32.f16 s8, s8",
        "vcvtt.f32.f16 s13, s9",
        "vcvtb.f32.f16 s9, s9",
        "vcvtt.f32.f16 s14, s10",
        "vcvtb.f32.f16 s10, s10",
        "vcvtt.f32.f16 s15, s11",
        "vcvtb.f32.f16 s11, s11"
    ],
    [
        "vcvtt.f32.f16 s24, s24",
        "vcvtt.f32.f16 s29, s25",
        "vcvtt.f32.f16 s30, s26",
        "vcvtt.f32.f16 s31, s27",
        "vcvtb.f32.f16 s25, s25",
        "vcvtb.f32.f16 s26, s26",
        "vcvtb.f32.f16 s27, s27",
        "vcvtb.f32.f16 s28, s28"
    ],
    [
        "vmla.f32 s16, s8, s0",
        "vmla.f32 s17, s12, s0",
        "vmla.f32 s18, s9, s0",
        "vmla.f32 s19, s13, s0",
        "vmla.f32 s20, s10, s0",
        "vmla.f32 s21, s14, s0",
        "vmla.f32 s22, s11, s0",
        "vmla.f32 s23, s15, s0"
    ],
    [
        "vmla.f32 s16, s24, s1",
        "vmla.f32 s17, s25, s1",
        "vmla.f32 s18, s29, s1",
        "vmla.f32 s19, s26, s1",
        "vmla.f32 s20, s30, s1",
        "vmla.f32 s21, s27, s1",
        "vmla.f32 s22, s31, s1",
        "vmla.f32 s23, s28, s1"
    ]
);
block!(
    oddhalf4,
    4,
    "{{s16-s19}}",
    "{{s8-s9}}",
    "{{s24-s26}}",
    [
        "vcvtt.f32.f16 s12, s8",
        "vcvtb.f32.f16 s8, s8",
        "vcvtt.f32.f16 s13, s9",
        "vcvtb.f32.f16 s9, s9"
    ],
    [
        "vcvtt.f32.f16 s24, s24",
        "vcvtt.f32.f16 s27, s25",
        "vcvtb.f32.f16 s25, s25",
        "vcvtb.f32.f16 s26, s26"
    ],
    [
        "vmla.f32 s16, s8, s0",
        "vmla.f32 s17, s12, s0",
        "vmla.f32 s18, s9, s0",
        "vmla.f32 s19, s13, s0"
    ],
    [
        "vmla.f32 s16, s24, s1",
        "vmla.f32 s17, s25, s1",
        "vmla.f32 s18, s27, s1",
        "vmla.f32 s19, s26, s1"
    ]
);
block!(
    oddhalf2,
    2,
    "{{s16-s17}}",
    "{{s8}}",
    "{{s24-s25}}",
    ["vcvtt.f32.f16 s12, s8", "vcvtb.f32.f16 s8, s8"],
    ["vcvtt.f32.f16 s24, s24", "vcvtb.f32.f16 s25, s25"],
    ["vmla.f32 s16, s8, s0", "vmla.f32 s17, s12, s0"],
    ["vmla.f32 s16, s24, s1", "vmla.f32 s17, s25, s1"]
);

/// `out_j += Σ_i x_i W[i][j]` for every output, the sum for `i` ascending; returns `false`
/// without touching `out` when `weights` is shorter than `x.len() * out.len()` or there is
/// no input, for the portable kernel to handle.
pub(super) fn linear(x: &[f32], weights: &[f32], out: &mut [f32]) -> bool {
    let n = out.len();
    let inputs = x.len();
    let enough = inputs.checked_mul(n).is_some_and(|len| len <= weights.len());
    let Ok(stride) = u32::try_from(n.saturating_mul(4)) else {
        return false;
    };
    if !enough || inputs == 0 {
        return false;
    }
    let (pairs, odd) = (inputs / 2, inputs % 2);
    let mut first = 0;
    while first < n {
        let width = match n - first {
            8.. => 8,
            4..=7 => 4,
            2..=3 => 2,
            _ => 1,
        };
        let (Some(acc), Some(w)) = (out.get_mut(first..first + width), weights.get(first..)) else {
            return false;
        };
        let (acc, x, w) = (acc.as_mut_ptr(), x.as_ptr(), w.as_ptr());
        // SAFETY: `acc` is `out[first..first + width]`; the block reads `x[0..inputs]` and
        // `w[i * n + c]` for `i < inputs`, `c < width`. With `w = weights[first..]` and
        // `first + width <= n`, the largest index into `weights` is
        // `(inputs - 1) * n + n - 1 < inputs * n <= weights.len()`. All are `f32` slices, so
        // 4-byte aligned.
        unsafe {
            match width {
                8 => block8(acc, x, w, pairs, odd, (stride, stride)),
                4 => block4(acc, x, w, pairs, odd, (stride, stride)),
                2 => block2(acc, x, w, pairs, odd, (stride, stride)),
                _ => block1(acc, x, w, pairs, odd, (stride, stride)),
            }
        }
        first += width;
    }
    true
}

/// [`linear`] with binary16 weights (`weights` as their bits), each widened exactly by
/// `vcvtb`/`vcvtt` (IEEE half precision, the reset value of FPSCR.AHP) before its `vmla`.
/// Blocks of 8, 4 and 2 outputs read each input's weights as whole words; with an odd output
/// count the last output is computed weight by weight. Needs 4-byte aligned weights;
/// otherwise it returns `false` for the portable kernel.
pub(super) fn linear_f16(x: &[f32], weights: &[u16], out: &mut [f32]) -> bool {
    let n = out.len();
    let inputs = x.len();
    let enough = inputs.checked_mul(n).is_some_and(|len| len <= weights.len());
    let aligned = weights.as_ptr() as usize % 4 == 0;
    let Ok(stride) = u32::try_from(n.saturating_mul(2)) else {
        return false;
    };
    if !enough || inputs == 0 || !aligned {
        return false;
    }
    let (pairs, odd) = (inputs / 2, inputs % 2);
    // Rows start at `2 i n` bytes: all on a word for even `n`; for odd `n` the odd rows start
    // half a word off, and their blocks read from the half before.
    let odd_width = n % 2 == 1;
    let strides = if odd_width {
        (stride - 2, stride + 2)
    } else {
        (stride, stride)
    };
    let paired = n - n % 2;
    let mut first = 0;
    while first < paired {
        let width = match paired - first {
            8.. => 8,
            4..=7 => 4,
            _ => 2,
        };
        let (Some(acc), Some(w)) = (out.get_mut(first..first + width), weights.get(first..)) else {
            return false;
        };
        let (acc, x, w) = (acc.as_mut_ptr(), x.as_ptr(), w.as_ptr().cast::<f32>());
        // SAFETY: as in `linear`, with two bytes per weight. An even row's block reads the
        // words holding `weights[i n + first .. i n + first + width]`; `first` is even and the
        // slice 4-byte aligned, so they start on a word. For odd `n`, an odd row's block reads
        // from `weights[i n + first - 1]` (i ≥ 1) to `weights[i n + first + width]`, which is
        // at most `weights[i n + n - 1]` because `first + width <= n - 1`: inside the row.
        // Every index is below `inputs * n <= weights.len()`.
        unsafe {
            match (width, odd_width) {
                (8, false) => half8(acc, x, w, pairs, odd, strides),
                (4, false) => half4(acc, x, w, pairs, odd, strides),
                (_, false) => half2(acc, x, w, pairs, odd, strides),
                (8, true) => oddhalf8(acc, x, w, pairs, odd, strides),
                (4, true) => oddhalf4(acc, x, w, pairs, odd, strides),
                (_, true) => oddhalf2(acc, x, w, pairs, odd, strides),
            }
        }
        first += width;
    }
    if let Some(last) = out.get_mut(paired..).and_then(|o| o.first_mut()) {
        let mut a = *last;
        for (&xi, &h) in x.iter().zip(weights.iter().skip(paired).step_by(n.max(1))) {
            a += xi * widen(h);
        }
        *last = a;
    }
    true
}

/// One binary16 weight widened by `vcvtb.f32.f16` (exact, as [`linear_f16`]): the portable
/// kernel's widening on this target, for layers the blocks above cannot take.
#[inline(always)]
pub(super) fn widen(h: u16) -> f32 {
    let wide: u32;
    // SAFETY: register moves and a conversion only; no memory, stack or flags are touched.
    unsafe {
        asm!(
            "vmov s2, {bits}",
            "vcvtb.f32.f16 s2, s2",
            "vmov {wide}, s2",
            bits = in(reg) u32::from(h),
            wide = out(reg) wide,
            out("s2") _,
            options(pure, nomem, nostack, preserves_flags),
        );
    }
    f32::from_bits(wide)
}
