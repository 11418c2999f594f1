//! The processor-in-the-loop controller (see `firmware_example::pil`): `lp3 pil` loads a model
//! at `lp3_pil::MODEL_ADDR`, steps the plant on the host and exchanges one observation frame and one
//! action frame per control step with this firmware over UART0.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use cortex_m::peripheral::SYST;
use cortex_m_rt::entry;
use firmware_example::mcu::{self, print_str, println, CORE_HZ, SYST_MAX};
use firmware_example::pil::Controller;
use firmware_example::text::Line;
use firmware_example::uart;
use lp3_pil::{encode, Receiver, MAX_FRAME, MODEL_ADDR, MODEL_MAX, MODEL_OFFSET};

// Unlike `controller`, this image keeps a panic path in release: the frame code (postcard's
// COBS encoder and decoder) indexes slices with bounds checks the compiler cannot prove away.
// A panic prints its message over semihosting and ends QEMU with status 1, which `lp3 pil`
// reports; it never acts on a half-decoded frame.
use panic_semihosting as _;

/// Scratch for networks up to 2048 values wide.
const SCRATCH: usize = 4096;
/// The dial's percentile until the host moves it.
const START_PERCENTILE: f32 = 0.5;

/// The loaded model's bytes and the deadline in SysTick counts, from the header `lp3 pil`
/// wrote before them (`lp3_pil::image_header`).
#[allow(unsafe_code)]
fn loaded() -> (&'static [u8], u32) {
    let header = MODEL_ADDR as usize as *const u32;
    // SAFETY: the loader wrote the header's words at MODEL_ADDR, in code memory the image
    // leaves free (memory.x); nothing writes there while the firmware runs.
    let (len, deadline_ms) = unsafe { (header.read_volatile(), header.add(1).read_volatile()) };
    let len = len as usize;
    if len == 0 || len > MODEL_MAX {
        print_str("FAIL model: no model at lp3_pil::MODEL_ADDR (lp3 pil loads one)");
        mcu::exit(false);
    }
    let start = (MODEL_ADDR + MODEL_OFFSET) as usize as *const u8;
    // SAFETY: `len` bytes from the model's offset lie in the same free region (checked against
    // MODEL_MAX above) and are never written while borrowed.
    let bytes = unsafe { core::slice::from_raw_parts(start, len) };
    (bytes, deadline_ms.saturating_mul(CORE_HZ / 1000))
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
