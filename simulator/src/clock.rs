//! The simulated rig clock.

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};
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
///
/// A rig with a device that is really there (not simulated, not emulated) runs on
/// [`SimClock::real_time`] instead: it never reads earlier than the wall time since its
/// start, so the real device's own waits count, and every simulated wait sleeps its
/// full duration.
#[derive(Debug)]
pub struct SimClock {
    now_ns: AtomicU64,
    start: Timestamp,
    time_scale: f64,
    /// For a real-time clock: when it started, on the monotonic clock.
    real_since: Option<Instant>,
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
            real_since: None,
        }
    }

    /// A clock starting at the current wall-clock time that runs at least as fast as
    /// real time: a reading is the later of the simulated time and the start plus the
    /// monotonic time elapsed since (so a real device's waits count), and simulated
    /// waits sleep their full duration (time scale 1).
    pub fn real_time() -> Self {
        let mut c = Self::starting_now(1.0);
        c.real_since = Some(Instant::now());
        c
    }

    /// Whether this is a [`SimClock::real_time`] clock.
    pub fn is_real_time(&self) -> bool {
        self.real_since.is_some()
    }

    /// Moves a real-time clock up to real time (no-op otherwise).
    fn catch_up(&self) {
        if let Some(since) = self.real_since {
            let elapsed = u64::try_from(since.elapsed().as_nanos()).unwrap_or(u64::MAX);
            self.now_ns.fetch_max(
                self.start.as_nanos().saturating_add(elapsed),
                Ordering::AcqRel,
            );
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
        self.catch_up();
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
        self.catch_up();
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
    async fn a_real_time_clock_counts_real_waits_and_simulated_ones() {
        let c = SimClock::real_time();
        let t0 = Clock::now(&c);
        // A real device's wait, outside the clock: it still shows.
        std::thread::sleep(Duration::from_millis(30));
        let t1 = Clock::now(&c);
        assert!(
            t1.since(t0) >= Duration::from_millis(30),
            "{:?}",
            t1.since(t0)
        );
        // A simulated wait advances by its full duration and really sleeps it.
        let real = Instant::now();
        c.advance(Duration::from_millis(40)).await;
        assert!(real.elapsed() >= Duration::from_millis(40));
        assert!(Clock::now(&c).since(t1) >= Duration::from_millis(40));
        assert!(c.is_real_time() && !SimClock::new(t0, 0.0).is_real_time());
    }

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
