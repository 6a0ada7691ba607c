//! `vinescan recover IN.mcap.part [OUT.mcap]`: what a crash left, back into a valid
//! recording ([`vinescan_recording::recover()`] does the reading and writing).
//!
//! Exit 0 when a file was written (even one that recovers nothing but the header: the
//! report says so), 2 when the input is not an MCAP file, cannot be read, or the output
//! exists (it is never overwritten), 1 when writing the output fails.

use crate::cli::{CliError, RecoverArgs};
use std::process::ExitCode;
use vinescan_recording::{recover, RecoverError, Recovery};

/// Runs `vinescan recover`: writes the recovered file and prints the report (one JSON
/// object with `--json`).
pub fn run(args: RecoverArgs) -> Result<ExitCode, CliError> {
    let output = args
        .output
        .clone()
        .unwrap_or_else(|| vinescan_recording::recover::default_output(&args.input));
    if output == args.input {
        return Err(CliError::Input(format!(
            "{}: the output would be the input; name another OUT.mcap",
            output.display()
        )));
    }
    let r = recover(&args.input, &output).map_err(|e| match e {
        RecoverError::Write { .. } => CliError::Other(anyhow::anyhow!("{e}")),
        RecoverError::Io { ref path, .. } if *path != args.input => {
            CliError::Other(anyhow::anyhow!("{e}"))
        }
        _ => CliError::Input(e.to_string()),
    })?;
    if args.json {
        println!("{}", json(&args.input, &r));
    } else {
        print!("{}", text(&args.input, &r));
    }
    Ok(ExitCode::SUCCESS)
}

/// The `--json` report.
pub fn json(input: &std::path::Path, r: &Recovery) -> serde_json::Value {
    serde_json::json!({
        "input": input,
        "output": r.output,
        "input_bytes": r.input_bytes,
        "output_bytes": r.output_bytes,
        "closed": r.closed,
        "messages": r.messages,
        "topics": r.topics,
        "chunks_kept": r.chunks_kept,
        "chunks_dropped": r.chunks_dropped,
        "messages_dropped": r.messages_dropped,
        "tail_bytes_dropped": r.tail_bytes_dropped,
        "tail_reason": r.tail_reason,
        "metadata": r.metadata,
        "attachments": r.attachments,
        "points_complete": r.last_complete_point.as_ref().map_or(0, |p| p.points_done),
        "last_complete_point": r.last_complete_point.as_ref().map(|p| serde_json::json!({
            "phase": p.phase,
            "phase_index": p.phase_index,
            "point_index": p.point_index,
            "grid_x": p.grid_x,
            "grid_y": p.grid_y,
        })),
        "recordings_after_last_point": r.recordings_after_last_point,
    })
}

/// The text report.
pub fn text(input: &std::path::Path, r: &Recovery) -> String {
    let mut s = format!(
        "recovered {} ({} bytes) from {} ({} bytes)\n",
        r.output.display(),
        r.output_bytes,
        input.display(),
        r.input_bytes
    );
    let topics: Vec<String> = r.topics.iter().map(|(t, n)| format!("{t} {n}")).collect();
    s += &format!("  messages: {} ({})\n", r.messages, topics.join(", "));
    s += &format!(
        "  chunks: {} kept, {} dropped (data that does not decompress or fails its CRC)\n",
        r.chunks_kept, r.chunks_dropped
    );
    if r.messages_dropped > 0 {
        s += &format!(
            "  messages dropped: {} (their channel was in a dropped chunk)\n",
            r.messages_dropped
        );
    }
    if r.closed {
        s += "  the input was a closed recording (it has a data end); nothing was cut\n";
    } else {
        s += &format!("  tail dropped: {} bytes", r.tail_bytes_dropped);
        if let Some(why) = &r.tail_reason {
            s += &format!(" ({why})");
        }
        s += "\n";
    }
    match &r.last_complete_point {
        Some(p) => {
            s += &format!(
                "  last complete point: phase `{}` point {} (grid {}, {}); {} points complete\n",
                p.phase,
                p.point_index + 1,
                p.grid_x,
                p.grid_y,
                p.points_done
            );
        }
        None => s += "  no complete point\n",
    }
    if r.recordings_after_last_point > 0 {
        s += &format!(
            "  {} recordings of an incomplete point after it are kept in the file\n",
            r.recordings_after_last_point
        );
    }
    s
}
