//! The controller: the runtime in a 100 Hz SysTick loop against the plant (see the crate docs).
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use core::sync::atomic::Ordering;
use cortex_m_rt::{entry, exception};
use firmware_example::control::{self, step_line, Step, BOLD, CAUTIOUS, STEPS, SWITCH_AT};
use firmware_example::mcu::{self, print_str, println, TICKS};
use firmware_example::text::Line;

#[cfg(debug_assertions)]
use panic_semihosting as _;
// In release the link itself proves there is no panic path: panic-never leaves
// `rust_begin_unwind` undefined, so any reachable panic fails the link.
#[cfg(not(debug_assertions))]
use panic_never as _;

/// The model, read in place from flash.
static MODEL: &[u8] = &firmware_example::Aligned(*include_bytes!(env!("LP3_MODEL_PATH"))).0;
/// Scratch for the tiny reference shape (widest layer 16; 2 × 16 needed).
const SCRATCH: usize = 64;

#[exception]
fn SysTick() {
    TICKS.fetch_add(1, Ordering::Relaxed);
}

#[entry]
fn main() -> ! {
    let policy = mcu::boot(MODEL);
    print_str("fpu: round-to-nearest, no flush-to-zero");
    let mut line = Line::default();
    let mut scratch = [0.0f32; SCRATCH];
    let mut out = [0.0f32; 2];
    if policy.scratch_len() > SCRATCH || policy.action_dim() != 2 {
        print_str("FAIL model: not the tiny shape this example embeds");
        mcu::exit(false);
    }
    match policy.self_test(&mut scratch, &mut out) {
        Ok(n) => {
            line.push_str("self-test: ");
            line.push_dec(n as u32);
            line.push_str(" golden cases bit-exact");
            println(&line);
        }
        Err(_) => {
            print_str("FAIL self-test: a golden case differs");
            mcu::exit(false);
        }
    }
    line.clear();
    line.push_str("loop: ");
    line.push_dec(STEPS as u32);
    line.push_str(" steps at 100 Hz; percentile ");
    push_percent(&mut line, CAUTIOUS);
    line.push_str(" then ");
    push_percent(&mut line, BOLD);
    line.push_str(" from step ");
    line.push_dec(SWITCH_AT as u32);
    println(&line);

    let Some(peripherals) = cortex_m::Peripherals::take() else {
        mcu::exit(false);
    };
    let mut syst = peripherals.SYST;
    mcu::start_systick(&mut syst, 100);
    let mut last_tick = TICKS.load(Ordering::Relaxed);
    let mut missed = 0u32;
    let mut digest = 0x811c_9dc5u32;
    let result = control::run(
        &policy,
        &mut scratch,
        || {
            while TICKS.load(Ordering::Relaxed) == last_tick {
                cortex_m::asm::wfi();
            }
            let now = TICKS.load(Ordering::Relaxed);
            if now.wrapping_sub(last_tick) > 1 {
                missed += 1;
            }
            last_tick = now;
        },
        |step: &Step| {
            for a in step.action {
                digest = (digest ^ a.to_bits()).wrapping_mul(0x0100_0193);
            }
            step_line(step, &mut line);
            println(&line);
        },
    );
    let ok = result.is_ok() && missed == 0;
    line.clear();
    match result {
        Ok(plant) => {
            line.push_str("summary: steps ");
            line.push_dec(STEPS as u32);
            line.push_str(" missed-ticks ");
            line.push_dec(missed);
            line.push_str(" final-position ");
            line.push_hex(plant.position.to_bits());
            line.push_str(" action-digest ");
            line.push_hex(digest);
            line.push_str(" stack-high-water ");
            line.push_dec(mcu::stack_high_water() as u32);
            line.push_str(if ok { " OK" } else { " FAIL" });
        }
        Err(_) => line.push_str("FAIL control loop stopped early"),
    }
    println(&line);
    mcu::exit(ok);
}

fn push_percent(line: &mut Line, q: f32) {
    line.push_dec((q * 100.0 + 0.5) as u32);
    line.push_str("%");
}
