//! UART0 of the MPS2 boards (an ARM CMSDK APB UART), polled: QEMU connects it to the host's
//! `-serial` backend.

use core::ptr::{read_volatile, write_volatile};

const BASE: usize = 0x4000_4000;
const DATA: usize = BASE;
const STATE: usize = BASE + 0x04;
const CTRL: usize = BASE + 0x08;
const BAUDDIV: usize = BASE + 0x10;
const TX_FULL: u32 = 1 << 0;
const RX_FULL: u32 = 1 << 1;
const TX_ENABLE: u32 = 1 << 0;
const RX_ENABLE: u32 = 1 << 1;

#[allow(unsafe_code)]
fn read(addr: usize) -> u32 {
    // SAFETY: a register of the UART, which the MPS2 memory map places at this address.
    unsafe { read_volatile(addr as *const u32) }
}

#[allow(unsafe_code)]
fn write(addr: usize, value: u32) {
    // SAFETY: as in `read`.
    unsafe { write_volatile(addr as *mut u32, value) }
}

/// Enables the transmitter and the receiver (the divisor is the smallest the UART accepts; under
/// QEMU the line runs as fast as the host backend).
pub fn init() {
    write(BAUDDIV, 16);
    write(CTRL, TX_ENABLE | RX_ENABLE);
}

/// Sends `bytes`, waiting while the transmit buffer is full.
pub fn send(bytes: &[u8]) {
    for b in bytes {
        while read(STATE) & TX_FULL != 0 {}
        write(DATA, *b as u32);
    }
}

/// The next received byte, if one is waiting.
pub fn try_receive() -> Option<u8> {
    (read(STATE) & RX_FULL != 0).then(|| read(DATA) as u8)
}
