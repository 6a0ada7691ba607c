//! A small deterministic generator (xorshift) for the property tests, so that they need
//! no dependency.

/// Xorshift64; seed it with anything but 0.
pub(crate) struct Rng(pub(crate) u64);

impl Rng {
    /// The next value.
    pub(crate) fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}
