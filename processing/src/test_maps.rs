//! Depth maps for the unit tests.

/// A `w` × `h` map at `base`, with `f(u, v)` painted over it where it is `Some`.
pub fn map(w: usize, h: usize, base: u16, f: impl Fn(usize, usize) -> Option<u16>) -> Vec<u16> {
    (0..w * h)
        .map(|i| f(i % w, i / w).unwrap_or(base))
        .collect()
}
