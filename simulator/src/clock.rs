//! The simulated rig clock.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use vinescan_drivers::Clock;
use vinescan_protocol::time::Timestamp;

/// A [`Clock`] that runs on simulated time: it starts at the wall-clock time of its
/// creation and moves only when a simulated device waits ([`SimClock::advance`]), by the
/// wait's full duration. The real sleep is that duration times `sim.time_scale`; with a
/// scale of 0 nothing sleeps at all, so a 20-minute scan runs as fast as the CPU allows
/// and its timestamps still read 20 minutes.
///
/// Every acquisition advances the clock by its own duration before returning, so
/// successive acquisitions are strictly increasing in time. [`Clock::now`] never goes
/// backwards.
#[derive(Debug)]
pub struct SimClock {
    now_ns: AtomicU64,
    start: Timestamp,
    time_scale: f64,
}

impl SimClock {
    /// A clock starting at `start` whose waits sleep `time_scale` × their duration
    /// (non-finite or negative scales count as 0).
    pub fn new(start: Timestamp, time_scale: f64) -> Self {
        let time_scale = if time_scale.is_finite() && time_scale > 0.0 {
            time_scale
        } else {
            0.0
        };
        Self {
            now_ns: AtomicU64::new(start.as_nanos()),
            start,
            time_scale,
        }
    }

    /// A clock starting at the current wall-clock time.
    pub fn starting_now(time_scale: f64) -> Self {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
            .unwrap_or(0);
        Self::new(Timestamp(wall), time_scale)
    }

    /// The scale of real sleeps (0 = none).
    pub fn time_scale(&self) -> f64 {
        self.time_scale
    }

    /// When the clock started.
    pub fn start(&self) -> Timestamp {
        self.start
    }

    /// Simulated time since the clock started.
    pub fn elapsed(&self) -> Duration {
        self.now().since(self.start)
    }

    /// Advances simulated time by `d` at once, without sleeping.
    pub fn sim_advance_now(&self, d: Duration) {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        // fetch_update never fails with a closure that always returns Some.
        let _ = self
            .now_ns
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |v| {
                Some(v.saturating_add(ns))
            });
    }

    /// A simulated wait of `d`: advances the clock by `d` at once, then sleeps
    /// `d · time_scale` of real time (not at all for a scale of 0).
    ///
    /// Cancel safety: cancel-safe; the simulated time has already passed when the sleep
    /// starts, so a cancelled wait still counts in full.
    pub async fn advance(&self, d: Duration) {
        self.sim_advance_now(d);
        if self.time_scale > 0.0 && !d.is_zero() {
            tokio::time::sleep(d.mul_f64(self.time_scale)).await;
        }
    }
}

#[async_trait::async_trait]
impl Clock for SimClock {
    fn now(&self) -> Timestamp {
        Timestamp(self.now_ns.load(Ordering::Acquire))
    }

    /// A simulated wait: [`SimClock::advance`] (full `d` of rig time, `d · time_scale`
    /// of real sleep, none at scale 0).
    async fn sleep(&self, d: Duration) {
        self.advance(d).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn advances_by_full_durations_without_sleeping_at_scale_zero() {
        let c = SimClock::new(Timestamp(1_000), 0.0);
        let real = std::time::Instant::now();
        tokio::time::timeout(Duration::from_secs(5), c.advance(Duration::from_secs(3600)))
            .await
            .expect("advance at scale 0 must not sleep");
        assert!(real.elapsed() < Duration::from_secs(1));
        assert_eq!(c.now(), Timestamp(1_000 + 3_600_000_000_000));
        assert_eq!(c.elapsed(), Duration::from_secs(3600));
    }

    #[tokio::test(start_paused = true)]
    async fn sleeps_scaled_durations() {
        let c = SimClock::new(Timestamp(0), 0.5);
        let t0 = tokio::time::Instant::now();
        c.advance(Duration::from_secs(10)).await;
        assert_eq!(t0.elapsed(), Duration::from_secs(5));
        assert_eq!(c.elapsed(), Duration::from_secs(10));
    }

    #[tokio::test]
    async fn trait_sleep_is_a_simulated_wait() {
        let c: std::sync::Arc<dyn Clock> = std::sync::Arc::new(SimClock::new(Timestamp(0), 0.0));
        let real = std::time::Instant::now();
        tokio::time::timeout(Duration::from_secs(5), c.sleep(Duration::from_secs(3)))
            .await
            .expect("sleep at scale 0 must not sleep");
        assert!(real.elapsed() < Duration::from_secs(1));
        assert_eq!(c.now(), Timestamp(3_000_000_000));
    }

    #[test]
    fn starts_at_wall_clock_time() {
        let c = SimClock::starting_now(0.0);
        assert!(c.now().as_nanos() > 1_600_000_000_000_000_000);
        assert_eq!(SimClock::new(Timestamp(0), f64::NAN).time_scale(), 0.0);
    }
}
