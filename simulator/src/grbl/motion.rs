//! Trapezoidal motion of one planner block, in machine millimetres and seconds.

use crate::profile::Profile;

/// The feed and acceleration a straight move along `dir` (unit vector) may have: the
/// largest that keeps every axis within its own limit.
pub fn limits(dir: [f64; 2], max_rate_mm_s: [f64; 2], accel: [f64; 2]) -> (f64, f64) {
    let mut v = f64::INFINITY;
    let mut a = f64::INFINITY;
    for i in 0..2 {
        let u = dir[i].abs();
        if u > 1e-12 {
            v = v.min(max_rate_mm_s[i] / u);
            a = a.min(accel[i] / u);
        }
    }
    (v, a)
}

/// One block being played: a straight line from `from` to `to`.
#[derive(Debug, Clone, PartialEq)]
pub struct Move {
    from: [f64; 2],
    /// Target, machine mm.
    pub to: [f64; 2],
    dir: [f64; 2],
    length: f64,
    /// Cruise speed asked for, mm/s (already limited per axis).
    v: f64,
    a: f64,
    /// Distance covered before the current profile started.
    base: f64,
    profile: Profile,
    t: f64,
    holding: bool,
}

impl Move {
    /// From rest at `from` to rest at `to` at up to `v` mm/s, accelerating at `a`.
    pub fn new(from: [f64; 2], to: [f64; 2], v: f64, a: f64) -> Move {
        let dx = [to[0] - from[0], to[1] - from[1]];
        let length = dx[0].hypot(dx[1]);
        let dir = if length > 0.0 {
            [dx[0] / length, dx[1] / length]
        } else {
            [0.0, 0.0]
        };
        Move {
            from,
            to,
            dir,
            length,
            v,
            a,
            base: 0.0,
            profile: Profile::trapezoid(length, v, a),
            t: 0.0,
            holding: false,
        }
    }

    /// The unit direction of travel.
    pub fn dir(&self) -> [f64; 2] {
        self.dir
    }

    /// Total duration of the current profile, s (for a fresh move: the move time).
    pub fn duration(&self) -> f64 {
        self.profile.duration_s()
    }

    /// Plays `dt` s; returns the time left over once the current profile has ended.
    pub fn advance(&mut self, dt: f64) -> f64 {
        let left = self.profile.duration_s() - self.t;
        if dt >= left {
            self.t = self.profile.duration_s();
            dt - left.max(0.0)
        } else {
            self.t += dt;
            0.0
        }
    }

    /// Whether the current profile has ended (at the target unless held).
    pub fn profile_done(&self) -> bool {
        self.t >= self.profile.duration_s()
    }

    /// Whether the move has reached its target.
    pub fn done(&self) -> bool {
        self.profile_done() && !self.holding
    }

    /// Where the carriage is.
    pub fn position(&self) -> [f64; 2] {
        if self.done() {
            return self.to;
        }
        let s = self.base + self.profile.at(self.t).0;
        [
            self.from[0] + self.dir[0] * s,
            self.from[1] + self.dir[1] * s,
        ]
    }

    /// Current speed, mm/s.
    pub fn speed(&self) -> f64 {
        if self.profile_done() {
            0.0
        } else {
            self.profile.at(self.t).1
        }
    }

    /// Starts decelerating to a stop along the path (no-op if already holding).
    pub fn hold(&mut self) {
        if self.holding || self.done() {
            return;
        }
        let (s, v) = self.profile.at(self.t);
        self.base += s;
        self.profile = Profile::stop(v, self.length - self.base, self.a);
        self.t = 0.0;
        self.holding = true;
    }

    /// After a hold: a fresh trapezoid over what is left.
    pub fn resume(&mut self) {
        if !self.holding {
            return;
        }
        self.base += self.profile.at(self.t).0;
        self.profile = Profile::trapezoid(self.length - self.base, self.v, self.a);
        self.t = 0.0;
        self.holding = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trapezoid_time_matches_preflight() {
        let m = Move::new([0.0, 0.0], [100.0, 0.0], 50.0, 200.0);
        let want = vinescan_protocol::preflight::trapezoid_move_time(100.0, 3000.0, 200.0);
        assert!((m.duration() - want.as_secs_f64()).abs() < 1e-9);
    }

    #[test]
    fn per_axis_limits_bind_the_combined_feed() {
        let d = std::f64::consts::FRAC_1_SQRT_2;
        let (v, a) = limits([d, d], [100.0, 50.0], [200.0, 200.0]);
        assert!((v - 50.0 / d).abs() < 1e-9);
        assert!((a - 200.0 / d).abs() < 1e-9);
    }

    #[test]
    fn hold_then_resume_reaches_target() {
        let mut m = Move::new([0.0, 0.0], [100.0, 0.0], 50.0, 200.0);
        m.advance(1.0);
        m.hold();
        let at_hold = m.position()[0];
        m.advance(10.0);
        assert!(m.profile_done() && !m.done());
        let stopped = m.position()[0];
        assert!(stopped > at_hold && stopped < 100.0);
        m.resume();
        m.advance(100.0);
        assert!(m.done());
        assert_eq!(m.position(), [100.0, 0.0]);
    }
}
