//! The `$N` settings table: GRBL 1.1 defaults, with the machine's own values from the
//! config.

use super::config::GrblEmulatorConfig;

/// Settings printed as integers (the rest with three decimals).
const INTEGER: [u16; 17] = [0, 1, 2, 3, 4, 5, 6, 10, 13, 20, 21, 22, 23, 26, 30, 31, 32];

/// GRBL 1.1 defaults (`defaults.h`, generic machine) for every setting it lists.
const DEFAULTS: [(u16, f64); 34] = [
    (0, 10.0),
    (1, 25.0),
    (2, 0.0),
    (3, 0.0),
    (4, 0.0),
    (5, 0.0),
    (6, 0.0),
    (10, 1.0),
    (11, 0.010),
    (12, 0.002),
    (13, 0.0),
    (20, 0.0),
    (21, 0.0),
    (22, 0.0),
    (23, 0.0),
    (24, 25.0),
    (25, 500.0),
    (26, 250.0),
    (27, 1.0),
    (30, 1000.0),
    (31, 0.0),
    (32, 0.0),
    (100, 250.0),
    (101, 250.0),
    (102, 250.0),
    (110, 500.0),
    (111, 500.0),
    (112, 500.0),
    (120, 10.0),
    (121, 10.0),
    (122, 10.0),
    (130, 200.0),
    (131, 200.0),
    (132, 200.0),
];

/// The settings of one emulated controller.
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    values: Vec<(u16, f64)>,
}

impl Settings {
    /// GRBL's defaults with the config's machine values.
    pub fn from_config(cfg: &GrblEmulatorConfig) -> Self {
        let mut s = Settings {
            values: DEFAULTS.to_vec(),
        };
        let b = |v: bool| if v { 1.0 } else { 0.0 };
        for (n, v) in [
            (20, b(cfg.soft_limits)),
            (21, b(cfg.hard_limits)),
            (22, b(cfg.homing)),
            (25, cfg.homing_seek_mm_min),
            (100, cfg.steps_per_mm[0]),
            (101, cfg.steps_per_mm[1]),
            (110, cfg.max_rate_mm_min[0]),
            (111, cfg.max_rate_mm_min[1]),
            (120, cfg.acceleration_mm_s2[0]),
            (121, cfg.acceleration_mm_s2[1]),
            (130, cfg.travel_mm[0]),
            (131, cfg.travel_mm[1]),
        ] {
            s.put(n, v);
        }
        s
    }

    fn put(&mut self, n: u16, v: f64) {
        if let Some(slot) = self.values.iter_mut().find(|(k, _)| *k == n) {
            slot.1 = v;
        }
    }

    /// The value of `$n` (0 for an unknown one).
    pub fn get(&self, n: u16) -> f64 {
        self.values
            .iter()
            .find(|(k, _)| *k == n)
            .map_or(0.0, |(_, v)| *v)
    }

    /// Whether `$n` is set (non-zero).
    pub fn flag(&self, n: u16) -> bool {
        self.get(n) != 0.0
    }

    /// `$n=v` as GRBL checks it: the GRBL status code of a refusal.
    pub fn set(&mut self, n: f64, v: f64) -> Result<(), u8> {
        if !(n.fract() == 0.0 && (0.0..=255.0).contains(&n)) {
            return Err(3);
        }
        // Checked above: an integer in 0..=255.
        let n = n as u16;
        if !self.values.iter().any(|(k, _)| *k == n) {
            return Err(3);
        }
        if v < 0.0 {
            return Err(4);
        }
        let v = if INTEGER.contains(&n) { v.trunc() } else { v };
        if n == 0 && v < 3.0 {
            return Err(6);
        }
        if n == 20 && v != 0.0 && !self.flag(22) {
            return Err(10);
        }
        if (100..=122).contains(&n) && v == 0.0 {
            // GRBL takes it, then divides by it; refuse instead (documented).
            return Err(4);
        }
        self.put(n, v);
        Ok(())
    }

    /// The `$$` listing, one `$N=value` line each (no line endings).
    pub fn lines(&self) -> Vec<String> {
        self.values
            .iter()
            .map(|(n, v)| {
                if INTEGER.contains(n) {
                    format!("${n}={}", *v as i64)
                } else {
                    format!("${n}={v:.3}")
                }
            })
            .collect()
    }
}
