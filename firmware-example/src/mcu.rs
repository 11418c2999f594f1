//! What only the MCU has: semihosting output and exit, the FPU mode, SysTick, stack painting.

use crate::text::Line;
use core::sync::atomic::AtomicU32;
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_semihosting::debug::{self, EXIT_FAILURE, EXIT_SUCCESS};
use cortex_m_semihosting::hio;

/// Core clock of the MPS2 boards under QEMU, Hz (SysTick counts at this rate).
pub const CORE_HZ: u32 = 25_000_000;
/// Largest SysTick reload value (24 bits).
pub const SYST_MAX: u32 = 0x00ff_ffff;

/// Writes a line and a newline to the host's stdout (ignored if semihosting is absent).
pub fn println(line: &Line) {
    if let Ok(mut out) = hio::hstdout() {
        let _ = out.write_all(line.as_bytes());
        let _ = out.write_all(b"\n");
    }
}

/// Writes a string and a newline.
pub fn print_str(s: &str) {
    let mut line = Line::default();
    line.push_str(s);
    println(&line);
}

/// Ends the QEMU run with status 0 (`ok`) or 1, and never returns.
pub fn exit(ok: bool) -> ! {
    debug::exit(if ok { EXIT_SUCCESS } else { EXIT_FAILURE });
    #[allow(clippy::empty_loop)]
    loop {}
}

/// The FPU mode the bit-exact contract needs: round to nearest, no flush-to-zero, no default-NaN
/// mode. Returns the FPSCR bits when the mode is wrong. Cores without an FPU (thumbv7m) use
/// compiler-builtins' soft float, which is IEEE round-to-nearest with subnormals.
pub fn check_fpu_mode() -> Result<(), u32> {
    #[cfg(target_abi = "eabihf")]
    {
        use cortex_m::register::fpscr::{self, RMode};
        let f = fpscr::read();
        if f.fz() || f.dn() || f.rmode() != RMode::Nearest {
            return Err(f.bits());
        }
    }
    Ok(())
}

/// SysTick interrupts seen since boot.
pub static TICKS: AtomicU32 = AtomicU32::new(0);

/// Starts SysTick with interrupts at `hz`.
pub fn start_systick(syst: &mut SYST, hz: u32) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(CORE_HZ / hz - 1);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
}

/// Starts SysTick free-running at its full 24-bit range, without interrupts, for measuring.
pub fn start_free_running(syst: &mut SYST) {
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(SYST_MAX);
    syst.clear_current();
    syst.disable_interrupt();
    syst.enable_counter();
}

/// SysTick counts elapsed while `f` ran (valid for spans under 2^24 counts, no interrupt).
pub fn measure_ticks(f: impl FnOnce()) -> u32 {
    let before = SYST::get_current();
    f();
    let after = SYST::get_current();
    before.wrapping_sub(after) & SYST_MAX
}

/// Instructions per SysTick count, measured: a `subs; bne` loop of known length is timed. Under
/// `-icount shift=0` one instruction is 1 ns of virtual time, so this reads 40 at 25 MHz.
pub fn instructions_per_tick() -> u32 {
    const LOOPS: u32 = 200_000;
    // cortex_m::asm::delay(n) runs n + 1 iterations of two instructions.
    let ticks = measure_ticks(|| cortex_m::asm::delay(LOOPS - 1));
    if ticks == 0 {
        return 0;
    }
    (2 * LOOPS + ticks / 2) / ticks
}

/// The stack between `_stack_end` (bottom) and `_stack_start` (top), for painting.
#[allow(unsafe_code)]
fn stack_bounds() -> (usize, usize) {
    extern "C" {
        static _stack_start: u32;
        static _stack_end: u32;
    }
    // Only the symbols' addresses are taken, never their contents.
    (
        core::ptr::addr_of!(_stack_end) as usize,
        core::ptr::addr_of!(_stack_start) as usize,
    )
}

const PAINT: u32 = 0xC0DE_5AFE;

/// Fills the unused stack (below the current stack pointer, minus a margin) with a pattern.
#[allow(unsafe_code)]
pub fn paint_stack() {
    let (bottom, _) = stack_bounds();
    let sp = cortex_m::register::msp::read() as usize;
    let mut addr = bottom;
    while addr + 256 < sp {
        // SAFETY: [bottom, sp - 256) is stack memory below the live frames; nothing lives there.
        unsafe { core::ptr::write_volatile(addr as *mut u32, PAINT) };
        addr += 4;
    }
}

/// Deepest stack use since [`paint_stack`], in bytes.
#[allow(unsafe_code)]
pub fn stack_high_water() -> usize {
    let (bottom, top) = stack_bounds();
    let mut addr = bottom;
    // SAFETY: reads words of the stack region painted earlier.
    while addr < top && unsafe { core::ptr::read_volatile(addr as *const u32) } == PAINT {
        addr += 4;
    }
    top - addr
}

/// The boot checks every image makes: paints the stack, requires the FPU mode of the bit-exact
/// contract, and validates the embedded model. On failure prints `FAIL …` and exits 1.
pub fn boot(model: &'static [u8]) -> lp3_runtime::Policy<'static> {
    paint_stack();
    let mut line = Line::default();
    if let Err(bits) = check_fpu_mode() {
        line.push_str("FAIL fpu mode: fpscr ");
        line.push_hex(bits);
        println(&line);
        exit(false);
    }
    match lp3_runtime::Policy::from_bytes(model) {
        Ok(p) => p,
        Err(e) => {
            line.push_str("FAIL model: ");
            line.push_str(format_error_name(&e));
            println(&line);
            exit(false);
        }
    }
}

/// A short name for a model error, without `core::fmt`.
pub fn format_error_name(e: &lp3_runtime::format::FormatError) -> &'static str {
    use lp3_runtime::format::FormatError::*;
    match e {
        Truncated { .. } => "Truncated",
        BadMagic { .. } => "BadMagic",
        UnsupportedVersion { .. } => "UnsupportedVersion",
        BadCrc { .. } => "BadCrc",
        BadBody => "BadBody",
        LayerDimMismatch { .. } => "LayerDimMismatch",
        NonFiniteWeight { .. } => "NonFiniteWeight",
        _ => "InvalidModel",
    }
}
