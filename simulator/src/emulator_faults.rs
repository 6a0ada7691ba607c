//! The entries of the emulators' `faults` lists (`[emulators.grbl]`,
//! `[emulators.dt9836]`, `[emulators.temper]`): each device's own fault, fired either at
//! its count (`after_lines`, `after_transfers`, `after_queries`) or, with `probability`
//! (above 0, at most 1) and `seed` (default 0) instead, at every line, transfer or query
//! with that probability, reproducibly: the same seed fires at the same calls. Each
//! entry draws from its own generator once per call, whether or not another fired, so
//! entries with the same seed and probability fire together: give each its own seed.
//!
//! [`RandomSchedule`] is the one random trigger, shared with the simulated devices'
//! `sim.faults` ([`crate::faults`]).

use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};
use serde::de::{DeserializeOwned, Deserializer, Error as _};
use serde::ser::{Error as _, Serializer};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use vinescan_protocol::config::ConfigError;

/// Most faults an emulator's `faults` list may hold.
pub const MAX_EMULATOR_FAULTS: usize = 64;

/// Why `probability` cannot be a fault's probability, if it cannot: it must be above 0
/// and at most 1 (NaN is not).
pub(crate) fn check_probability(probability: f64) -> Result<(), String> {
    if probability > 0.0 && probability <= 1.0 {
        Ok(())
    } else {
        Err(format!("must be above 0 and at most 1 (got {probability})"))
    }
}

/// Fires at each call with a probability, from its own seeded generator.
#[derive(Debug, Clone)]
pub(crate) struct RandomSchedule {
    probability: f64,
    rng: SmallRng,
}

impl RandomSchedule {
    /// A schedule firing with `probability` (checked by [`check_probability`]) from
    /// `seed`.
    pub(crate) fn new(probability: f64, seed: u64) -> Result<Self, String> {
        check_probability(probability)?;
        Ok(Self {
            probability,
            rng: SmallRng::seed_from_u64(seed),
        })
    }

    /// Draws for one call: whether the fault fires at it.
    pub(crate) fn fires(&mut self) -> bool {
        self.rng.random_bool(self.probability)
    }
}

/// A device fault that an emulator's `faults` list holds.
pub trait CountedFault: Clone + Serialize + DeserializeOwned {
    /// The key of its count in the entry (`after_lines`, ...).
    const COUNT_KEY: &'static str;

    /// Why the fault cannot be used, if it cannot (its trigger aside).
    fn check(&self) -> Result<(), String>;
}

/// One entry of an emulator's `faults` list: `fault`, fired at its own count, or, with
/// a probability, at random instead (its count then unused). In TOML, the fault's table
/// with `probability` and `seed` added: `{ kind = "short_read", probability = 0.01,
/// seed = 3 }`.
#[derive(Debug, Clone, PartialEq)]
pub struct EmulatorFault<F> {
    /// The device's fault.
    pub fault: F,
    /// `probability`, as given (NaN for a TOML `nan`, which arrives as null).
    probability: Option<f64>,
    /// `seed`, as given.
    seed: Option<u64>,
    /// Whether the entry gave its count key (an error with `probability`).
    count_given: bool,
}

impl<F> From<F> for EmulatorFault<F> {
    /// The fault at its own count.
    fn from(fault: F) -> Self {
        Self {
            fault,
            probability: None,
            seed: None,
            count_given: true,
        }
    }
}

impl<F: CountedFault> EmulatorFault<F> {
    /// `fault` at every call with `probability`, from `seed`.
    pub fn random(fault: F, probability: f64, seed: u64) -> Self {
        Self {
            fault,
            probability: Some(probability),
            seed: Some(seed),
            count_given: false,
        }
    }

    /// The probability and seed when the fault fires at random, `None` when at its count.
    pub fn random_trigger(&self) -> Option<(f64, u64)> {
        self.probability.map(|p| (p, self.seed.unwrap_or(0)))
    }

    /// Why the entry cannot be used, if it cannot: the key below the entry (`""` for
    /// the fault itself) and the reason.
    fn check(&self) -> Result<(), (&'static str, String)> {
        self.fault.check().map_err(|reason| ("", reason))?;
        match self.probability {
            Some(_) if self.count_given => Err((
                ".probability",
                format!(
                    "give either `{}` (fire at that count) or `probability` (fire at \
                     random), not both",
                    F::COUNT_KEY
                ),
            )),
            Some(p) => check_probability(p).map_err(|reason| (".probability", reason)),
            None if self.seed.is_some() => Err((
                ".seed",
                "a seed needs `probability` (it seeds the random firing)".into(),
            )),
            None => Ok(()),
        }
    }
}

impl<'de, F: CountedFault> Deserialize<'de> for EmulatorFault<F> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let mut table = Map::<String, Value>::deserialize(d)?;
        let probability = match table.remove("probability") {
            None => None,
            // serde_json has no NaN: a TOML `nan` arrives as null.
            Some(Value::Null) => Some(f64::NAN),
            Some(v) => Some(v.as_f64().ok_or_else(|| {
                D::Error::custom(format!("probability: a number is wanted, not {v}"))
            })?),
        };
        let seed = match table.remove("seed") {
            None => None,
            Some(v) => Some(v.as_u64().ok_or_else(|| {
                D::Error::custom(format!(
                    "seed: a whole number from 0 to 2^64 - 1 is wanted, not {v}"
                ))
            })?),
        };
        let count_given = table.contains_key(F::COUNT_KEY);
        let fault = F::deserialize(Value::Object(table)).map_err(D::Error::custom)?;
        Ok(Self {
            fault,
            probability,
            seed,
            count_given,
        })
    }
}

impl<F: CountedFault> Serialize for EmulatorFault<F> {
    /// The fault's table with `probability` and `seed` when given (then without its
    /// count unless the entry gave one), so that it reads back the same.
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut v = serde_json::to_value(&self.fault).map_err(S::Error::custom)?;
        if let Value::Object(table) = &mut v {
            if !self.count_given {
                table.remove(F::COUNT_KEY);
            }
            if let Some(p) = self.probability {
                table.insert("probability".into(), p.into());
            }
            if let Some(seed) = self.seed {
                table.insert("seed".into(), seed.into());
            }
        }
        v.serialize(s)
    }
}

/// The faults of `list` fired at their count.
pub(crate) fn counted<F>(list: &[EmulatorFault<F>]) -> impl Iterator<Item = &F> {
    list.iter()
        .filter(|f| f.probability.is_none())
        .map(|f| &f.fault)
}

/// The random entries of an emulator's `faults` list, each with its own generator, and
/// how many times they fired.
#[derive(Debug, Clone)]
pub(crate) struct RandomFaults<F> {
    entries: Vec<(RandomSchedule, F)>,
    fired: u64,
}

impl<F: CountedFault> RandomFaults<F> {
    /// The random entries of `list` (an entry with an unusable probability, which
    /// validation refuses, never fires).
    pub(crate) fn new(list: &[EmulatorFault<F>]) -> Self {
        let entries = list
            .iter()
            .filter_map(|f| {
                let (p, seed) = f.random_trigger()?;
                Some((RandomSchedule::new(p, seed).ok()?, f.fault.clone()))
            })
            .collect();
        Self { entries, fired: 0 }
    }

    /// Draws once for every entry (one line, transfer or query): the faults that fire,
    /// in list order.
    pub(crate) fn draw(&mut self) -> Vec<F> {
        let mut out = Vec::new();
        for (schedule, fault) in &mut self.entries {
            if schedule.fires() {
                out.push(fault.clone());
            }
        }
        self.fired += out.len() as u64;
        out
    }

    /// Random faults fired so far.
    pub(crate) fn fired(&self) -> u64 {
        self.fired
    }
}

/// Checks an emulator's `faults` list: at most [`MAX_EMULATOR_FAULTS`], each fault and
/// its trigger, naming `<table>.faults`, `<table>.faults[i]` or
/// `<table>.faults[i].probability` (or `.seed`).
pub(crate) fn check_fault_list<F: CountedFault>(
    table: &str,
    faults: &[EmulatorFault<F>],
) -> Result<(), ConfigError> {
    if faults.len() > MAX_EMULATOR_FAULTS {
        return Err(ConfigError::new(
            format!("{table}.faults"),
            format!(
                "at most {MAX_EMULATOR_FAULTS} faults (got {})",
                faults.len()
            ),
        ));
    }
    for (i, f) in faults.iter().enumerate() {
        f.check().map_err(|(key, reason)| {
            ConfigError::new(format!("{table}.faults[{i}]{key}"), reason)
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grbl::GrblFault;

    fn list(toml_list: &str) -> Vec<EmulatorFault<GrblFault>> {
        #[derive(Deserialize)]
        struct L {
            f: Vec<EmulatorFault<GrblFault>>,
        }
        toml::from_str::<L>(&format!("f = {toml_list}"))
            .unwrap_or_else(|e| panic!("{toml_list}: {e}"))
            .f
    }

    fn key_of(toml_list: &str) -> String {
        check_fault_list("emulators.grbl", &list(toml_list))
            .expect_err(toml_list)
            .key
    }

    #[test]
    fn an_entry_is_counted_or_random_and_round_trips() {
        let l = list(
            r#"[{ kind = "drop_reply", after_lines = 3 },
                { kind = "alarm", code = 2, probability = 0.5, seed = 9 },
                { kind = "hang_up", probability = 1 }]"#,
        );
        check_fault_list("emulators.grbl", &l).unwrap();
        assert_eq!(l[0].random_trigger(), None);
        assert_eq!(l[1].random_trigger(), Some((0.5, 9)));
        assert_eq!(l[2].random_trigger(), Some((1.0, 0)), "seed 0 by default");
        assert_eq!(counted(&l).count(), 1);
        let json = serde_json::to_value(&l[1]).unwrap();
        assert_eq!(json["probability"], 0.5);
        let back: EmulatorFault<GrblFault> = serde_json::from_value(json).unwrap();
        assert_eq!(back, l[1]);
        // The fault's own keys are still checked.
        #[derive(Debug, Deserialize)]
        #[allow(dead_code)]
        struct L {
            f: Vec<EmulatorFault<GrblFault>>,
        }
        let e = toml::from_str::<L>(r#"f = [{ kind = "drop_reply", bogus = 1 }]"#).unwrap_err();
        assert!(e.to_string().contains("unknown field `bogus`"), "{e}");
        let e = toml::from_str::<L>(r#"f = [{ kind = "drop_reply", probability = "often" }]"#)
            .unwrap_err();
        assert!(e.to_string().contains("probability: a number"), "{e}");
    }

    #[test]
    fn bad_triggers_name_their_key() {
        assert_eq!(
            key_of(
                r#"[{ kind = "drop_reply" }, { kind = "drop_reply", after_lines = 0, probability = 0.1 }]"#
            ),
            "emulators.grbl.faults[1].probability",
            "a count and a probability"
        );
        for p in ["0", "1.5", "-0.1", "nan", "inf"] {
            assert_eq!(
                key_of(&format!(
                    r#"[{{ kind = "drop_reply", probability = {p} }}]"#
                )),
                "emulators.grbl.faults[0].probability",
                "probability {p}"
            );
        }
        assert_eq!(
            key_of(r#"[{ kind = "drop_reply", seed = 4 }]"#),
            "emulators.grbl.faults[0].seed",
            "a seed without a probability"
        );
        assert_eq!(
            key_of(r#"[{ kind = "alarm", code = 0, probability = 0.1 }]"#),
            "emulators.grbl.faults[0]",
            "the fault's own check"
        );
        let many = format!("[{}]", vec![r#"{ kind = "drop_reply" }"#; 65].join(","));
        assert_eq!(key_of(&many), "emulators.grbl.faults");
    }

    #[test]
    fn random_faults_draw_from_their_own_seed() {
        let draws = |l: &[EmulatorFault<GrblFault>]| {
            let mut r = RandomFaults::new(l);
            let v: Vec<usize> = (0..1000).map(|_| r.draw().len()).collect();
            (v, r.fired())
        };
        let drop_reply = || GrblFault::DropReply { after_lines: 0 };
        let a = [EmulatorFault::random(drop_reply(), 0.1, 1)];
        let (va, fired) = draws(&a);
        assert_eq!(draws(&a).0, va, "the same seed");
        assert_ne!(draws(&[EmulatorFault::random(drop_reply(), 0.1, 2)]).0, va);
        assert!((60..=140).contains(&fired), "{fired} of 1000 at 0.1");
        // A counted entry never fires at random.
        assert_eq!(draws(&[drop_reply().into()]).1, 0);
        // An unusable probability (not validated) never fires and never panics.
        assert_eq!(
            draws(&[EmulatorFault::random(drop_reply(), f64::NAN, 1)]).1,
            0
        );
    }
}
