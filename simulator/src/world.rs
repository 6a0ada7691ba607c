//! The one world every simulated device of a rig shares: the scene, where the gantry has
//! put it, whether the fan blows, and the air temperature.
//!
//! Assumptions:
//! - A scene point's rig-frame position is its vine-frame position plus
//!   `(gantry − gantry_centre)` in x and y; z is unchanged (the vine hangs from the
//!   carriage, the carriage moves in a plane parallel to the array). The vine does not
//!   swing after a move (the real one does; the scan's settle pause is for that).
//! - Leaves sway with RMS `world.fan_sway_mm` per axis while the fan runs and 1 % of it
//!   when it does not; the bunch never moves.
//! - True air temperature: `world.temperature_c + 0.2·sin(2πt/30 min + φ₁) +
//!   0.1·sin(2πt/11 min + φ₂)` (within ±0.3 °C over tens of minutes), `t` simulated
//!   seconds since the clock started, phases from the seed.

use crate::geometry::{self, Vec3};
use crate::scene::Scene;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use std::sync::{Arc, Mutex, MutexGuard};
use vinescan_protocol::capture::Position;
use vinescan_protocol::config::{ShadowMotion, WorldConfig};
use vinescan_protocol::time::Timestamp;

/// The world shared by a rig's simulated devices.
pub type SharedWorld = Arc<Mutex<World>>;

/// Locks `world`, recovering from a poisoned lock (the world stays consistent: every
/// critical section only assigns plain values).
pub fn lock(world: &SharedWorld) -> MutexGuard<'_, World> {
    world
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// Leaf sway with the fan off, as a fraction of `world.fan_sway_mm` (assumption).
const STILL_SWAY_FRACTION: f64 = 0.01;

/// The simulated world.
#[derive(Debug)]
pub struct World {
    cfg: WorldConfig,
    scene: Arc<Scene>,
    epoch: Timestamp,
    gantry: Position,
    fan_on: bool,
    temperature_phase: [f64; 2],
}

/// What the devices need of the world at one instant, taken out of the lock.
#[derive(Debug, Clone)]
pub struct Snapshot {
    /// The instant, on the rig clock.
    pub at: Timestamp,
    /// The scene, vine frame.
    pub scene: Arc<Scene>,
    /// Vine frame to rig frame shift in x and y, mm (`gantry − gantry_centre`).
    pub vine_offset_mm: [f64; 2],
    /// Rig-frame centre of every leaf at `at` (rest position, shift and sway).
    pub leaf_centres_mm: Vec<Vec3>,
    /// Whether the fan runs.
    pub fan_on: bool,
    /// True air temperature at `at`, °C.
    pub temperature_c: f64,
    /// Whether the leaves' shadows follow their sway (`sim.world.shadows`).
    pub shadows: ShadowMotion,
}

impl Snapshot {
    /// Rig-frame position of a vine-frame point that does not sway.
    pub fn to_rig(&self, p: Vec3) -> Vec3 {
        [
            p[0] + self.vine_offset_mm[0],
            p[1] + self.vine_offset_mm[1],
            p[2],
        ]
    }
}

impl World {
    /// A new world for `cfg`, its scene generated from `seed`, time measured from `epoch`.
    /// The gantry starts at (0, 0) with the fan off.
    pub fn new(cfg: &WorldConfig, seed: u64, epoch: Timestamp) -> World {
        let mut rng = SmallRng::seed_from_u64(seed ^ 0x7e3b_0000_0000_0002);
        World {
            cfg: cfg.clone(),
            scene: Arc::new(Scene::generate(cfg, seed)),
            epoch,
            gantry: Position::new(0.0, 0.0),
            fan_on: false,
            temperature_phase: [
                rng.random_range(0.0..std::f64::consts::TAU),
                rng.random_range(0.0..std::f64::consts::TAU),
            ],
        }
    }

    /// The world's configuration.
    pub fn config(&self) -> &WorldConfig {
        &self.cfg
    }

    /// The scene, vine frame.
    pub fn scene(&self) -> &Arc<Scene> {
        &self.scene
    }

    /// Where the gantry carriage is.
    pub fn gantry_position(&self) -> Position {
        self.gantry
    }

    pub(crate) fn set_gantry_position(&mut self, p: Position) {
        self.gantry = p;
    }

    /// Whether the fan runs.
    pub fn fan_running(&self) -> bool {
        self.fan_on
    }

    pub(crate) fn set_fan_running(&mut self, on: bool) {
        self.fan_on = on;
    }

    /// Vine frame to rig frame shift in x and y, mm.
    pub fn vine_offset_mm(&self) -> [f64; 2] {
        [
            self.gantry.x_mm - self.cfg.gantry_centre_x_mm,
            self.gantry.y_mm - self.cfg.gantry_centre_y_mm,
        ]
    }

    fn seconds(&self, at: Timestamp) -> f64 {
        at.since(self.epoch).as_secs_f64()
    }

    /// True air temperature at `at`, °C (see the module docs for the drift).
    pub fn true_temperature_c(&self, at: Timestamp) -> f64 {
        let t = self.seconds(at);
        let tau = std::f64::consts::TAU;
        self.cfg.temperature_c
            + 0.2 * (tau * t / 1800.0 + self.temperature_phase[0]).sin()
            + 0.1 * (tau * t / 660.0 + self.temperature_phase[1]).sin()
    }

    /// Current leaf sway amplitude, mm.
    pub fn sway_amplitude_mm(&self) -> f64 {
        if self.fan_on {
            self.cfg.fan_sway_mm
        } else {
            STILL_SWAY_FRACTION * self.cfg.fan_sway_mm
        }
    }

    /// The state of the world at `at`.
    pub fn snapshot(&self, at: Timestamp) -> Snapshot {
        let offset = self.vine_offset_mm();
        let t = self.seconds(at);
        let amp = self.sway_amplitude_mm();
        let leaf_centres_mm = self
            .scene
            .leaves
            .iter()
            .map(|l| {
                let c = geometry::add(l.centre_mm, l.sway_offset_mm(t, amp));
                [c[0] + offset[0], c[1] + offset[1], c[2]]
            })
            .collect();
        Snapshot {
            at,
            scene: Arc::clone(&self.scene),
            vine_offset_mm: offset,
            leaf_centres_mm,
            fan_on: self.fan_on,
            temperature_c: self.true_temperature_c(at),
            shadows: self.cfg.shadows,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn temperature_drifts_slowly_within_bounds() {
        let w = World::new(&WorldConfig::default(), 3, Timestamp(0));
        let mut prev = w.true_temperature_c(Timestamp(0));
        for s in 1..3600u64 {
            let t = w.true_temperature_c(Timestamp(s * 1_000_000_000));
            assert!((t - 23.0).abs() <= 0.3 + 1e-9);
            assert!((t - prev).abs() < 0.002);
            prev = t;
        }
    }

    #[test]
    fn vine_moves_with_the_gantry() {
        let mut w = World::new(&WorldConfig::default(), 3, Timestamp(0));
        w.set_gantry_position(Position::new(700.0, 700.0));
        assert_eq!(w.vine_offset_mm(), [0.0, 0.0]);
        w.set_gantry_position(Position::new(750.0, 680.0));
        let s = w.snapshot(Timestamp(0));
        assert_eq!(s.to_rig([1.0, 2.0, 3.0]), [51.0, -18.0, 3.0]);
    }
}
