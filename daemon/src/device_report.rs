//! How the one-device commands (`vinescan daq`, `vinescan camera`) print what they did
//! and choose their exit code.

use std::process::ExitCode;
use vinescan_drivers::{DeviceError, ErrorKind};

/// Prints `result` (one JSON object with `--json`, else `text` of it on stdout, or one
/// `error:` line on stderr) and gives the exit code: 0 done, 2 for a request the device
/// refused as invalid, 1 for a device that failed.
pub fn finish(
    result: Result<serde_json::Value, DeviceError>,
    json: bool,
    text: fn(&serde_json::Value),
) -> ExitCode {
    match result {
        Ok(report) => {
            if json {
                println!("{report}");
            } else {
                text(&report);
            }
            ExitCode::SUCCESS
        }
        Err(e) => {
            if json {
                println!(
                    "{}",
                    serde_json::json!({"ok": false, "error": e.to_string(), "kind": e.kind.name()})
                );
            } else {
                eprintln!("error: {e}");
            }
            if e.kind == ErrorKind::InvalidArgument {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
