//! # firmware-example
//!
//! `lp3-runtime` inside a fixed-rate controller loop on a Cortex-M4F (`thumbv7em-none-eabihf`),
//! run under QEMU `mps2-an386` with semihosting. This library part holds what is the same on
//! every target — the plant, the loop, and allocation-free text output — so host tests can
//! replay the loop and compare the firmware's action bits with their own.
//!
//! Binaries (`cargo xtask firmware` builds and runs them):
//! * `controller`: checks the FPU mode, validates the embedded model, runs its golden self-test,
//!   then runs [`control::STEPS`] SysTick-paced control steps against [`plant::Plant`], switching
//!   the preference from the cautious to the bold percentile half-way. Prints one line per step
//!   with the action bits and a summary; exits 0 only if everything held.
//! * `conformance`: validates the embedded model, runs its golden self-test, and measures the
//!   instructions of one inference, the stack high-water mark, and the model size.
//! * `pil`: the processor-in-the-loop controller ([`pil`]). It reads its model from the address
//!   `lp3 pil` loads it at (`lp3_pil::MODEL_ADDR`), then answers observation frames from the
//!   host over UART0 with action frames (`lp3-pil`), one per control step.
#![no_std]
#![deny(unsafe_code)]
#![warn(missing_docs)]

pub mod control;
pub mod pil;
pub mod plant;
pub mod text;

#[cfg(all(target_arch = "arm", target_os = "none"))]
pub mod mcu;
#[cfg(all(target_arch = "arm", target_os = "none"))]
pub mod uart;

/// Places bytes on a 16-byte boundary, so an embedded model's arrays are aligned in flash and the
/// runtime reads them with plain float loads:
/// `static MODEL: &[u8] = &Aligned(*include_bytes!("policy.lp3")).0;`
#[repr(C, align(16))]
pub struct Aligned<T: ?Sized>(pub T);
