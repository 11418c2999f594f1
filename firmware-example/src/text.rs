//! Text output without `core::fmt`: a fixed-capacity line buffer with decimal and hex digits.
//!
//! `core::fmt` drags panic paths into the image; this keeps the firmware provably panic-free.

/// Capacity of a [`Line`] in bytes; longer text is cut.
pub const CAPACITY: usize = 160;

/// A line of ASCII text.
#[derive(Debug, Clone)]
pub struct Line {
    buf: [u8; CAPACITY],
    len: usize,
}

impl Default for Line {
    fn default() -> Self {
        Line {
            buf: [0; CAPACITY],
            len: 0,
        }
    }
}

impl Line {
    /// Empties the line.
    pub fn clear(&mut self) {
        self.len = 0;
    }

    /// The text so far.
    pub fn as_bytes(&self) -> &[u8] {
        self.buf.get(..self.len).unwrap_or(&[])
    }

    /// Appends one byte (dropped when full).
    pub fn push_byte(&mut self, b: u8) {
        if let Some(slot) = self.buf.get_mut(self.len) {
            *slot = b;
            self.len += 1;
        }
    }

    /// Appends a string.
    pub fn push_str(&mut self, s: &str) {
        for &b in s.as_bytes() {
            self.push_byte(b);
        }
    }

    /// Appends `v` in decimal.
    pub fn push_dec(&mut self, v: u32) {
        let mut digits = [0u8; 10];
        let mut n = v;
        let mut count = 0;
        for d in digits.iter_mut() {
            *d = b'0' + (n % 10) as u8;
            n /= 10;
            count += 1;
            if n == 0 {
                break;
            }
        }
        for &d in digits.iter().take(count).rev() {
            self.push_byte(d);
        }
    }

    /// Appends `v` as 8 lower-case hex digits.
    pub fn push_hex(&mut self, v: u32) {
        for shift in (0..8).rev() {
            let nibble = ((v >> (shift * 4)) & 0xf) as u8;
            self.push_byte(if nibble < 10 {
                b'0' + nibble
            } else {
                b'a' + nibble - 10
            });
        }
    }
}
