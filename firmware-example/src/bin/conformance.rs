//! Conformance: the embedded model's golden self-test on this target, plus measurements.
//!
//! Prints `self-test: N cases bit-exact`, then `instructions-per-inference`, one line per
//! linear layer (its instructions alone and per multiply-accumulate), `stack-high-water`
//! (bytes) and `model-bytes`, and exits 0 only if every golden case matched.
#![no_std]
#![no_main]
#![deny(unsafe_code)]

use cortex_m_rt::entry;
use firmware_example::mcu::{self, print_str, println};
use firmware_example::text::Line;
use lp3_runtime::format::Weights;

#[cfg(not(debug_assertions))]
use panic_never as _;
#[cfg(debug_assertions)]
use panic_semihosting as _;

static MODEL: &[u8] = &firmware_example::Aligned(*include_bytes!(env!("LP3_MODEL_PATH"))).0;
/// Scratch for up to 256-wide layers.
const SCRATCH: usize = 512;
/// Largest action this runner handles.
const MAX_ACTION: usize = 32;

#[entry]
fn main() -> ! {
    let policy = mcu::boot(MODEL);
    let mut line = Line::default();
    let mut scratch = [0.0f32; SCRATCH];
    let mut out_buf = [0.0f32; MAX_ACTION];
    let Some(out) = out_buf.get_mut(..policy.action_dim()) else {
        print_str("FAIL action wider than this runner");
        mcu::exit(false);
    };
    if policy.scratch_len() > SCRATCH {
        print_str("FAIL model wider than this runner");
        mcu::exit(false);
    }
    let Some(mut peripherals) = cortex_m::Peripherals::take() else {
        mcu::exit(false);
    };
    mcu::start_free_running(&mut peripherals.SYST);
    let per_tick = mcu::instructions_per_tick();
    let result = policy.self_test(&mut scratch, out);
    // One inference, timed: the median preference at the zero observation.
    let zeros = [0.0f32; 128];
    let obs = zeros.get(..policy.observation_dim()).unwrap_or(&[]);
    let selector = policy.selector();
    let mut act_ok = true;
    let ticks = mcu::measure_ticks(|| {
        act_ok = policy.act(obs, selector.preference(), &mut scratch, out).is_ok();
    });
    let ok = match result {
        Ok(n) => {
            line.push_str("self-test: ");
            line.push_dec(n as u32);
            line.push_str(" cases bit-exact");
            println(&line);
            act_ok
        }
        Err(lp3_runtime::SelfTestError::Mismatch {
            case,
            index,
            expected,
            found,
        }) => {
            line.push_str("self-test FAILED: case ");
            line.push_dec(case as u32);
            line.push_str(" action ");
            line.push_dec(index as u32);
            line.push_str(" expected ");
            line.push_hex(expected);
            line.push_str(" found ");
            line.push_hex(found);
            println(&line);
            false
        }
        Err(_) => {
            print_str("self-test FAILED: a golden case could not be evaluated");
            false
        }
    };
    line.clear();
    line.push_str("instructions-per-inference ");
    line.push_dec(ticks.saturating_mul(per_tick));
    line.push_str(" (systick counts ");
    line.push_dec(ticks);
    line.push_str(" x ");
    line.push_dec(per_tick);
    line.push_str(" instructions per count)");
    println(&line);
    report_layers(&policy, &mut scratch, per_tick);
    line.clear();
    line.push_str("stack-high-water ");
    line.push_dec(mcu::stack_high_water() as u32);
    println(&line);
    line.clear();
    line.push_str("model-bytes ");
    line.push_dec(MODEL.len() as u32);
    println(&line);
    mcu::exit(ok);
}

/// Times each linear layer's kernel alone on scratch inputs and prints
/// `layer I (INxOUT): N instructions, X.XX per MAC`.
fn report_layers(policy: &lp3_runtime::Policy<'_>, scratch: &mut [f32; SCRATCH], per_tick: u32) {
    let (x, y) = scratch.split_at_mut(SCRATCH / 2);
    for (i, layer) in policy.model().network.layers.iter().enumerate() {
        let Some(linear) = layer.linear() else {
            continue;
        };
        let (input, output, bias) = (linear.input, linear.output, linear.bias);
        let (x, y) = (head(x, input), head_mut(y, output));
        let ticks = match linear.weights {
            Weights::F32(w) => mcu::measure_ticks(|| lp3_runtime::kernels::linear(x, w, bias, y)),
            Weights::F16(w) => mcu::measure_ticks(|| lp3_runtime::kernels::linear_f16(x, w, bias, y)),
        };
        let instructions = ticks.saturating_mul(per_tick);
        let macs = input as u32 * output as u32;
        let mut line = Line::default();
        line.push_str("layer ");
        line.push_dec(i as u32);
        line.push_str(" (");
        line.push_dec(input as u32);
        line.push_str("x");
        line.push_dec(output as u32);
        line.push_str("): ");
        line.push_dec(instructions);
        line.push_str(" instructions, ");
        // Two decimals without floats in the formatter.
        let hundredths = instructions.saturating_mul(100) / macs.max(1);
        line.push_dec(hundredths / 100);
        line.push_str(".");
        line.push_byte(b'0' + (hundredths / 10 % 10) as u8);
        line.push_byte(b'0' + (hundredths % 10) as u8);
        line.push_str(" per MAC");
        if matches!(linear.weights, Weights::F16(_)) {
            line.push_str(" (f16 weights)");
        }
        println(&line);
    }
}

fn head(x: &[f32], n: u16) -> &[f32] {
    x.get(..n as usize).unwrap_or(&[])
}

fn head_mut(y: &mut [f32], n: u16) -> &mut [f32] {
    y.get_mut(..n as usize).unwrap_or(&mut [])
}
