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

/// Wall-clock time, made monotonic (a step back of the system clock repeats the last
/// value instead of going backwards).
#[derive(Debug, Default)]
pub struct SystemClock {
    last: std::sync::atomic::AtomicU64,
}

impl SystemClock {
    /// A new system clock.
    pub fn new() -> Self {
        Self::default()
    }
}

impl Clock for SystemClock {
    fn now(&self) -> Timestamp {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        let prev = self
            .last
            .fetch_max(wall, std::sync::atomic::Ordering::AcqRel);
        Timestamp(prev.max(wall))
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
}
