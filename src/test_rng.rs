//! A small deterministic random number generator for the unit tests (xorshift64).

/// Xorshift64: the same sequence for the same seed, everywhere.
pub(crate) struct Xorshift(u64);

impl Xorshift {
    /// A generator from `seed` (made odd, so never the stuck state 0).
    pub(crate) fn new(seed: u64) -> Self {
        Self(seed | 1)
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }

    /// The next number in [0, 1), from its 53 top bits.
    pub(crate) fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}
