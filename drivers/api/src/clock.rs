//! The one clock every capture is stamped with.

use std::time::{Duration, SystemTime, UNIX_EPOCH};
use vinescan_protocol::time::Timestamp;

/// Source of acquisition timestamps. The daemon hands the same clock to every device of a
/// rig, so every message's log time is its acquisition time on one timeline. Real rigs use
/// [`SystemClock`]; the simulator supplies a clock that advances with simulated time.
#[async_trait::async_trait]
pub trait Clock: Send + Sync {
    /// The current time. Successive calls never go backwards.
    fn now(&self) -> Timestamp;

    /// Waits for `d` of rig time (the settle pause between a move and the recordings).
    /// The default waits in real time; a simulated clock advances its own time by `d`
    /// and waits `d` scaled by its time scale.
    ///
    /// Cancel safety: cancel-safe.
    async fn sleep(&self, d: Duration) {
        tokio::time::sleep(d).await;
    }
}

/// Wall-clock time anchored to the monotonic clock: the wall time is read once, when
/// the clock is made, and every later reading adds the monotonic time elapsed since. A
/// step of the system clock (NTP, an operator) after that moves nothing: timestamps
/// keep increasing at the rate of real time, never repeat and never go back.
#[derive(Debug)]
pub struct SystemClock {
    wall_at_start_ns: u64,
    start: std::time::Instant,
    last: std::sync::atomic::AtomicU64,
}

impl Default for SystemClock {
    fn default() -> Self {
        Self::new()
    }
}

impl SystemClock {
    /// A new clock, anchored to the wall time now.
    pub fn new() -> Self {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        Self::anchored(wall, std::time::Instant::now())
    }

    /// A clock that reads `wall_ns` at the monotonic instant `start`.
    pub fn anchored(wall_ns: u64, start: std::time::Instant) -> Self {
        Self {
            wall_at_start_ns: wall_ns,
            start,
            last: std::sync::atomic::AtomicU64::new(0),
        }
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Timestamp {
        let elapsed = u64::try_from(self.start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let t = self.wall_at_start_ns.saturating_add(elapsed);
        // Two threads reading in the same nanosecond still get distinct, increasing
        // stamps.
        let mut prev = self.last.load(std::sync::atomic::Ordering::Acquire);
        loop {
            let next = t.max(prev.saturating_add(1));
            match self.last.compare_exchange_weak(
                prev,
                next,
                std::sync::atomic::Ordering::AcqRel,
                std::sync::atomic::Ordering::Acquire,
            ) {
                Ok(_) => return Timestamp(next),
                Err(seen) => prev = seen,
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn system_clock_is_monotonic_and_recent() {
        let c = SystemClock::new();
        let a = c.now();
        let b = c.now();
        assert!(b >= a);
        assert!(a.as_nanos() > 1_600_000_000_000_000_000);
    }

    #[test]
    fn readings_follow_the_monotonic_clock_and_never_repeat() {
        // Anchored an hour in the past on the monotonic clock: the wall clock's own
        // steps play no part, only elapsed monotonic time does.
        let start = std::time::Instant::now();
        let c = SystemClock::anchored(1_000, start);
        let mut prev = c.now();
        assert!(prev.as_nanos() >= 1_000);
        for _ in 0..10_000 {
            let t = c.now();
            assert!(t > prev, "strictly increasing");
            prev = t;
        }
        let elapsed = u64::try_from(start.elapsed().as_nanos()).unwrap();
        assert!(prev.as_nanos() <= 1_000 + elapsed + 10_000);
    }
}
