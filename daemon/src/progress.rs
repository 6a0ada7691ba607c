//! The operator's progress bar on stderr: points, recordings/s, ETA.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use tokio::sync::watch;
use vinescan_protocol::proto::v1::ScanStatus;

/// Shows progress until the status channel closes or `stop` is notified. On a terminal it
/// draws a bar; otherwise it prints a line at every tenth of the scan and on state changes.
pub async fn show(
    mut status: watch::Receiver<ScanStatus>,
    stop: std::sync::Arc<tokio::sync::Notify>,
) {
    let tty = std::io::stderr().is_terminal();
    let bar = if tty {
        let b = ProgressBar::with_draw_target(Some(0), ProgressDrawTarget::stderr_with_hz(5));
        let style = ProgressStyle::with_template(
            "{spinner} [{elapsed_precise}] {bar:32.green/white} {pos}/{len} points  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
        b.set_style(style);
        b.enable_steady_tick(std::time::Duration::from_millis(200));
        Some(b)
    } else {
        None
    };
    let mut last_decile = u32::MAX;
    let mut last_state = -1;
    loop {
        {
            let s = status.borrow_and_update();
            let state = crate::status_json::state_name(s.state);
            let eta = if s.eta_s >= 0.0 {
                format!("ETA {}", fmt_secs(s.eta_s))
            } else {
                "ETA -".into()
            };
            let msg = format!("{:.1} rec/s  {eta}  {state}", s.recordings_per_s);
            if let Some(b) = &bar {
                b.set_length(u64::from(s.points_total));
                b.set_position(u64::from(s.points_done));
                b.set_message(msg);
            } else {
                let decile = (s.points_done * 10)
                    .checked_div(s.points_total)
                    .unwrap_or(0);
                if decile != last_decile || s.state != last_state {
                    eprintln!(
                        "vinescan: {}/{} points  {msg}",
                        s.points_done, s.points_total
                    );
                    last_decile = decile;
                }
            }
            // State changes with a message (suspended, paused...) are printed in full; the
            // end of the scan is reported by the command itself.
            if s.state != last_state
                && !s.message.is_empty()
                && !crate::status_json::is_terminal(s.state)
            {
                match &bar {
                    Some(b) => b.println(format!("{state}: {}", s.message)),
                    None => eprintln!("vinescan: {state}: {}", s.message),
                }
            }
            last_state = s.state;
        }
        tokio::select! {
            changed = status.changed() => if changed.is_err() { break },
            _ = stop.notified() => break,
        }
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
}

fn fmt_secs(s: f64) -> String {
    let s = s.round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, (s % 3600) / 60, s % 60)
}

#[cfg(test)]
mod tests {
    #[test]
    fn eta_format() {
        assert_eq!(super::fmt_secs(3725.4), "1:02:05");
    }
}
