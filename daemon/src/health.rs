//! The daemon process's own health, for `control/status` and the soak test: resident
//! memory, threads and live async tasks. Linux `/proc/self`; `None` where unknown.

use serde::Serialize;

/// One reading of the process.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Health {
    /// Resident set size now, MiB (`VmRSS`).
    pub rss_mib: Option<f64>,
    /// Peak resident set size, MiB (`VmHWM`).
    pub peak_rss_mib: Option<f64>,
    /// OS threads of the process (`/proc/self/task`).
    pub threads: Option<usize>,
    /// Tasks alive on the calling Tokio runtime (none outside one).
    pub tasks_alive: Option<usize>,
}

/// Reads the process's health now.
pub fn snapshot() -> Health {
    let status = std::fs::read_to_string("/proc/self/status").ok();
    let mib = |field: &str| status.as_deref().and_then(|s| status_mib(s, field));
    Health {
        rss_mib: mib("VmRSS:"),
        peak_rss_mib: mib("VmHWM:"),
        threads: std::fs::read_dir("/proc/self/task")
            .ok()
            .map(Iterator::count),
        tasks_alive: tokio::runtime::Handle::try_current()
            .ok()
            .map(|h| h.metrics().num_alive_tasks()),
    }
}

/// Peak resident set size of this process, MiB, if known.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    status_mib(&status, "VmHWM:")
}

/// A `/proc/<pid>/status` field given in kB, as MiB.
fn status_mib(status: &str, field: &str) -> Option<f64> {
    let line = status.lines().find(|l| l.starts_with(field))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn status_fields_are_read_in_mib() {
        let s = "Name:\tvinescan\nVmHWM:\t  204800 kB\nVmRSS:\t  102400 kB\n";
        assert_eq!(status_mib(s, "VmRSS:"), Some(100.0));
        assert_eq!(status_mib(s, "VmHWM:"), Some(200.0));
        assert_eq!(status_mib(s, "VmSwap:"), None);
    }

    #[tokio::test]
    async fn a_snapshot_on_linux_has_memory_threads_and_tasks() {
        let h = snapshot();
        if cfg!(target_os = "linux") {
            assert!(h.rss_mib.is_some_and(|m| m > 0.0), "{h:?}");
            assert!(h.peak_rss_mib >= h.rss_mib, "{h:?}");
            assert!(h.threads.is_some_and(|t| t >= 1), "{h:?}");
        }
        let before = snapshot().tasks_alive.unwrap_or_default();
        let (tx, rx) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            let _ = rx.await;
        });
        assert_eq!(snapshot().tasks_alive, Some(before + 1));
        drop(tx);
        task.await.unwrap();
        assert_eq!(snapshot().tasks_alive, Some(before));
        assert_eq!(
            std::thread::spawn(snapshot).join().unwrap().tasks_alive,
            None
        );
    }
}
