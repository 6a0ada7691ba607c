//! The one timestamp type: nanoseconds since the Unix epoch on the daemon's clock.
//!
//! Every message's MCAP log time is its acquisition time in this unit.

use std::time::Duration;

/// Nanoseconds since 1970-01-01T00:00:00Z on the scan clock.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub struct Timestamp(pub u64);

impl Timestamp {
    /// The timestamp as nanoseconds since the epoch.
    pub fn as_nanos(self) -> u64 {
        self.0
    }

    /// This timestamp plus a duration (saturating).
    pub fn plus(self, d: Duration) -> Timestamp {
        let ns = u64::try_from(d.as_nanos()).unwrap_or(u64::MAX);
        Timestamp(self.0.saturating_add(ns))
    }

    /// Time elapsed from `earlier` to `self`, zero if `earlier` is later.
    pub fn since(self, earlier: Timestamp) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    /// As a protobuf `google.protobuf.Timestamp`.
    pub fn to_proto(self) -> prost_types::Timestamp {
        prost_types::Timestamp {
            seconds: (self.0 / 1_000_000_000) as i64,
            nanos: (self.0 % 1_000_000_000) as i32,
        }
    }

    /// An RFC 3339-like UTC rendering (`2026-12-14T16:55:17.123Z`) for file names and logs.
    pub fn to_rfc3339(self) -> String {
        let secs = self.0 / 1_000_000_000;
        let millis = (self.0 % 1_000_000_000) / 1_000_000;
        let days = secs / 86_400;
        let rem = secs % 86_400;
        let (y, m, d) = civil_from_days(days as i64);
        format!(
            "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{millis:03}Z",
            rem / 3600,
            (rem % 3600) / 60,
            rem % 60
        )
    }
}

/// Days since 1970-01-01 to a (year, month, day) civil date (proleptic Gregorian).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn proto_conversion_splits_seconds_and_nanos() {
        let t = Timestamp(1_700_000_000_123_456_789);
        let p = t.to_proto();
        assert_eq!(p.seconds, 1_700_000_000);
        assert_eq!(p.nanos, 123_456_789);
    }

    #[test]
    fn rfc3339_rendering_of_known_instants() {
        assert_eq!(Timestamp(0).to_rfc3339(), "1970-01-01T00:00:00.000Z");
        // 2026-12-14T16:55:17.5Z
        assert_eq!(
            Timestamp(1_797_267_317_500_000_000).to_rfc3339(),
            "2026-12-14T16:55:17.500Z"
        );
        // leap day
        assert_eq!(
            Timestamp(951_782_400 * 1_000_000_000).to_rfc3339(),
            "2000-02-29T00:00:00.000Z"
        );
    }
}
