//! A token bucket: the control plane's rate limit per verb (`zenoh.control_rate_per_s`,
//! `zenoh.control_burst`).

use std::time::{Duration, Instant};

/// Takes up to `burst` requests at once, then `rate_per_s` per second.
#[derive(Debug, Clone)]
pub struct TokenBucket {
    burst: f64,
    rate_per_s: f64,
    tokens: f64,
    last: Instant,
}

impl TokenBucket {
    /// A full bucket.
    pub fn new(rate_per_s: f64, burst: u32) -> Self {
        let burst = f64::from(burst.max(1));
        Self {
            burst,
            rate_per_s: rate_per_s.max(1e-3),
            tokens: burst,
            last: Instant::now(),
        }
    }

    /// Takes a token at `now`, or says how long until one is there.
    pub fn take_at(&mut self, now: Instant) -> Result<(), Duration> {
        let dt = now.saturating_duration_since(self.last).as_secs_f64();
        self.last = now.max(self.last);
        self.tokens = (self.tokens + dt * self.rate_per_s).min(self.burst);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            Ok(())
        } else {
            // At most 1 / 1e-3 s with the rate clamped above; `MAX` if arithmetic ever
            // gave NaN or infinity.
            Err(
                Duration::try_from_secs_f64((1.0 - self.tokens) / self.rate_per_s)
                    .unwrap_or(Duration::MAX),
            )
        }
    }

    /// Takes a token now.
    pub fn take(&mut self) -> Result<(), Duration> {
        self.take_at(Instant::now())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_then_the_rate() {
        let t0 = Instant::now();
        let mut b = TokenBucket::new(2.0, 3);
        for _ in 0..3 {
            assert!(b.take_at(t0).is_ok());
        }
        let wait = b.take_at(t0).unwrap_err();
        assert!((wait.as_secs_f64() - 0.5).abs() < 1e-6, "{wait:?}");
        assert!(b.take_at(t0 + Duration::from_millis(499)).is_err());
        assert!(b.take_at(t0 + Duration::from_millis(510)).is_ok());
        // Never more than the burst, however long it waited.
        let later = t0 + Duration::from_secs(100);
        for _ in 0..3 {
            assert!(b.take_at(later).is_ok());
        }
        assert!(b.take_at(later).is_err());
    }
}
