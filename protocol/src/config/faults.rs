//! `[faults]`: what the daemon does by itself about a device fault before it suspends
//! the scan (the policy is the daemon's `fault_policy` module).

use super::bounds;
use super::ConfigError;
use serde::{Deserialize, Serialize};

/// Most automatic retries of one step.
pub const MAX_RETRIES: u32 = 10;

/// `[faults]`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultsConfig {
    /// Automatic retries of an idempotent step (an acoustic recording, a depth frame, an
    /// env reading) after a timeout, transfer error, short read or frame drop, before the
    /// scan suspends (0 to 10; never for motion).
    #[serde(default = "default_retries")]
    pub retries: u32,
}

fn default_retries() -> u32 {
    2
}

impl Default for FaultsConfig {
    fn default() -> Self {
        Self {
            retries: default_retries(),
        }
    }
}

impl FaultsConfig {
    /// Checks the bound of `faults.retries`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        bounds::int("faults.retries", self.retries, 0, MAX_RETRIES)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn retries_are_bounded_and_named() {
        assert!(FaultsConfig::default().validate().is_ok());
        let e = FaultsConfig { retries: 11 }
            .validate()
            .expect_err("11 > 10");
        assert!(e.to_string().contains("faults.retries"), "{e}");
    }
}
