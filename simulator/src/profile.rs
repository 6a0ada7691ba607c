//! The trapezoidal velocity profile both simulated gantries play: the in-process
//! `SimGantry` and the GRBL emulator's planner blocks.

use std::time::Duration;

/// A 1-D velocity profile ending at rest: accelerate from `v0` to `vp`, cruise,
/// decelerate to 0, covering `length` mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Profile {
    pub(crate) length: f64,
    v0: f64,
    vp: f64,
    accel: f64,
    decel: f64,
    t_acc: f64,
    t_cruise: f64,
    t_dec: f64,
}

impl Profile {
    const REST: Profile = Profile {
        length: 0.0,
        v0: 0.0,
        vp: 0.0,
        accel: 0.0,
        decel: 0.0,
        t_acc: 0.0,
        t_cruise: 0.0,
        t_dec: 0.0,
    };

    /// From rest to rest over `length` mm at up to `v` mm/s, accelerating and
    /// decelerating at `a` mm/s² (the profile [`trapezoid_move_time`] times).
    pub(crate) fn trapezoid(length: f64, v: f64, a: f64) -> Profile {
        if !(length.is_finite() && length > 0.0 && v.is_finite() && v > 0.0 && a > 0.0) {
            return Profile::REST;
        }
        let vp = if length >= v * v / a {
            v
        } else {
            (a * length).sqrt()
        };
        let t_acc = vp / a;
        Profile {
            length,
            v0: 0.0,
            vp,
            accel: a,
            decel: a,
            t_acc,
            t_cruise: ((length - vp * vp / a) / vp).max(0.0),
            t_dec: t_acc,
        }
    }

    /// From `v0` mm/s to rest at `a` mm/s², within `room` mm (harder if it must).
    pub(crate) fn stop(v0: f64, room: f64, a: f64) -> Profile {
        if !(v0 > 0.0 && room > 0.0 && a > 0.0) {
            return Profile::REST;
        }
        let length = (v0 * v0 / (2.0 * a)).min(room);
        let decel = v0 * v0 / (2.0 * length);
        Profile {
            length,
            v0,
            vp: v0,
            accel: a,
            decel,
            t_acc: 0.0,
            t_cruise: 0.0,
            t_dec: v0 / decel,
        }
    }

    pub(crate) fn duration(&self) -> Duration {
        Duration::try_from_secs_f64(self.duration_s()).unwrap_or(Duration::ZERO)
    }

    /// The duration in seconds.
    pub(crate) fn duration_s(&self) -> f64 {
        self.t_acc + self.t_cruise + self.t_dec
    }

    /// Distance covered and speed `t` seconds in.
    pub(crate) fn at(&self, t: f64) -> (f64, f64) {
        let t = t.max(0.0);
        if t < self.t_acc {
            return (
                self.v0 * t + 0.5 * self.accel * t * t,
                self.v0 + self.accel * t,
            );
        }
        let d_acc = self.v0 * self.t_acc + 0.5 * self.accel * self.t_acc * self.t_acc;
        if t < self.t_acc + self.t_cruise {
            return (d_acc + self.vp * (t - self.t_acc), self.vp);
        }
        let left = (self.t_acc + self.t_cruise + self.t_dec - t).max(0.0);
        (
            (self.length - 0.5 * self.decel * left * left).clamp(0.0, self.length),
            self.decel * left,
        )
    }
}
