//! The processor-in-the-loop controller (see `firmware_example::pil`): `lp3 pil` loads a model
//! at `PIL_MODEL_ADDR`, steps the plant on the host and exchanges one observation frame and one
//! action frame per control step with this firmware over UART0.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use cortex_m::peripheral::SYST;
use cortex_m_rt::entry;
use firmware_example::mcu::{self, print_str, println, SYST_MAX};
use firmware_example::pil::Controller;
use firmware_example::text::Line;
use firmware_example::{uart, PIL_MODEL_ADDR, PIL_MODEL_MAX};
use lp3_pil::{encode, Receiver, MAX_FRAME};

// Unlike `controller`, this image keeps a panic path in release: the frame code (postcard's
// COBS encoder and decoder) indexes slices with bounds checks the compiler cannot prove away.
// A panic prints its message over semihosting and ends QEMU with status 1, which `lp3 pil`
// reports; it never acts on a half-decoded frame.
use panic_semihosting as _;

/// Scratch for networks up to 2048 values wide.
const SCRATCH: usize = 4096;
/// The dial's percentile until the host moves it.
const START_PERCENTILE: f32 = 0.5;

/// The loaded model's bytes and the deadline (SysTick counts) `lp3 pil` wrote beside them.
#[allow(unsafe_code)]
fn loaded() -> (&'static [u8], u32) {
    let header = PIL_MODEL_ADDR as *const u32;
    // SAFETY: the loader wrote two words at PIL_MODEL_ADDR, in code memory the image leaves
    // free (memory.x); nothing writes there while the firmware runs.
    let (len, deadline) = unsafe { (header.read_volatile(), header.add(1).read_volatile()) };
    let len = len as usize;
    if len == 0 || len > PIL_MODEL_MAX {
        print_str("FAIL model: no model at PIL_MODEL_ADDR (lp3 pil loads one)");
        mcu::exit(false);
    }
    // SAFETY: `len` bytes from PIL_MODEL_ADDR + 16 lie in the same free region (checked against
    // PIL_MODEL_MAX above) and are never written while borrowed.
    let bytes = unsafe { core::slice::from_raw_parts((PIL_MODEL_ADDR + 16) as *const u8, len) };
    (bytes, deadline)
}

#[entry]
fn main() -> ! {
    let (model, deadline) = loaded();
    let policy = mcu::boot(model);
    let Some(peripherals) = cortex_m::Peripherals::take() else {
        mcu::exit(false);
    };
    let mut syst = peripherals.SYST;
    mcu::start_free_running(&mut syst);
    let per_count = mcu::instructions_per_tick();
    let mut scratch = [0.0f32; SCRATCH];
    if policy.scratch_len() > SCRATCH {
        print_str("FAIL model: wider than this firmware's scratch");
        mcu::exit(false);
    }
    let mut line = Line::default();
    line.push_str("pil: ready, model ");
    line.push_dec(model.len() as u32);
    line.push_str(" bytes, deadline ");
    line.push_dec(deadline);
    line.push_str(" SysTick counts, ");
    line.push_dec(per_count);
    line.push_str(" instructions per count");
    println(&line);
    uart::init();
    let mut controller = Controller::new(&policy, START_PERCENTILE);
    let mut rx = Receiver::default();
    let mut out = [0u8; MAX_FRAME];
    let (mut last, mut waited) = (SYST::get_current(), 0u32);
    loop {
        let mut answer = None;
        if let Some(frame) = uart::try_receive().and_then(|b| rx.push(b)) {
            answer = controller.on_frame(frame, |p, obs, pref, action| {
                let mut result = Ok(());
                let counts = mcu::measure_ticks(|| result = p.act(obs, pref, &mut scratch, action));
                result.map(|()| counts.saturating_mul(per_count))
            });
        }
        let now = SYST::get_current();
        waited = waited.saturating_add(last.wrapping_sub(now) & SYST_MAX);
        last = now;
        if answer.is_none() && controller.started() && waited > deadline {
            answer = Some(controller.on_deadline());
        }
        if let Some(frame) = answer {
            match encode(&frame, &mut out) {
                Ok(n) => uart::send(&out[..n]),
                Err(_) => {
                    print_str("FAIL an action frame does not fit its buffer");
                    mcu::exit(false);
                }
            }
            waited = 0;
        }
    }
}
