//! A small in-place radix-2 complex FFT (f64) for the array echo model: planned once per
//! size (twiddles and bit reversal), no allocation per transform. Kept in the simulator
//! rather than adding a dependency for one power-of-two size.

/// A complex number `[re, im]`.
pub(crate) type C64 = [f64; 2];

#[inline]
pub(crate) fn cmul(a: C64, b: C64) -> C64 {
    [a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0]]
}

/// A planned FFT of one power-of-two length.
#[derive(Debug, Clone)]
pub(crate) struct Fft {
    n: usize,
    /// `e^{−2πik/n}` for `k < n/2`.
    twiddles: Vec<C64>,
    rev: Vec<usize>,
}

impl Fft {
    /// A plan for length `n` (a power of two, at least 2).
    pub(crate) fn new(n: usize) -> Self {
        let n = n.max(2).next_power_of_two();
        let bits = n.trailing_zeros();
        let twiddles = (0..n / 2)
            .map(|k| {
                let a = -std::f64::consts::TAU * k as f64 / n as f64;
                [a.cos(), a.sin()]
            })
            .collect();
        let rev = (0..n)
            .map(|i| i.reverse_bits() >> (usize::BITS - bits))
            .collect();
        Self { n, twiddles, rev }
    }

    /// The transform length.
    pub(crate) fn len(&self) -> usize {
        self.n
    }

    /// In place: forward `X[k] = Σ x[n]·e^{−2πikn/N}`, or inverse without the 1/N.
    pub(crate) fn run(&self, x: &mut [C64], inverse: bool) {
        let n = self.n;
        debug_assert_eq!(x.len(), n);
        for i in 0..n {
            let j = self.rev[i];
            if j > i {
                x.swap(i, j);
            }
        }
        let mut len = 2;
        while len <= n {
            let half = len / 2;
            let stride = n / len;
            for start in (0..n).step_by(len) {
                for k in 0..half {
                    let w = self.twiddles[k * stride];
                    let w = if inverse { [w[0], -w[1]] } else { w };
                    let a = x[start + k];
                    let b = cmul(x[start + k + half], w);
                    x[start + k] = [a[0] + b[0], a[1] + b[1]];
                    x[start + k + half] = [a[0] - b[0], a[1] - b[1]];
                }
            }
            len *= 2;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fft_matches_a_naive_dft_and_inverts() {
        let n = 64;
        let x: Vec<C64> = (0..n)
            .map(|i| [((i * 7) % 13) as f64 - 6.0, ((i * 5) % 11) as f64 * 0.5])
            .collect();
        let mut y = x.clone();
        let f = Fft::new(n);
        f.run(&mut y, false);
        for (k, yk) in y.iter().enumerate() {
            let mut s = [0.0, 0.0];
            for (i, xi) in x.iter().enumerate() {
                let a = -std::f64::consts::TAU * (k * i) as f64 / n as f64;
                let p = cmul(*xi, [a.cos(), a.sin()]);
                s = [s[0] + p[0], s[1] + p[1]];
            }
            assert!((s[0] - yk[0]).abs() < 1e-9 && (s[1] - yk[1]).abs() < 1e-9);
        }
        f.run(&mut y, true);
        for (a, b) in x.iter().zip(&y) {
            assert!((a[0] - b[0] / n as f64).abs() < 1e-12);
            assert!((a[1] - b[1] / n as f64).abs() < 1e-12);
        }
    }
}
