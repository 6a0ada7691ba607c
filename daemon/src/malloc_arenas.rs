//! glibc's malloc arenas, capped for a long-running daemon.
//!
//! glibc gives threads their own arenas (up to 8 per core) and returns little of their
//! free memory to the system, so a daemon with Zenoh's, Tokio's and the live path's
//! threads grew by about 10 MiB a scan over 10 full scans with 8 live subscribers
//! (120 → 220 MiB), while the same load with two arenas stayed between 72 and 117 MiB
//! with no trend (`docs/VALIDATION.md`, load and soak). So the binary caps the arenas at
//! [`ARENAS`] at start, unless the operator chose a number (`MALLOC_ARENA_MAX`, or
//! `arena_max` in `GLIBC_TUNABLES`), which then wins.
//!
//! This module is the workspace's one `unsafe` block (`unsafe_code` is `deny`, not
//! `forbid`, for it).

/// Arenas the daemon asks glibc for.
pub const ARENAS: i32 = 2;

/// Caps glibc's malloc arenas at [`ARENAS`] unless the environment sets a cap; whether
/// it did. Call it first thing in `main`, before any thread starts.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
pub fn cap() -> bool {
    let chosen = std::env::var_os("MALLOC_ARENA_MAX").is_some()
        || std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("arena_max"));
    if chosen {
        return false;
    }
    // SAFETY: `mallopt` takes two integers and only sets a parameter of glibc's
    // allocator, under the allocator's own lock; no memory is handed over.
    unsafe { libc::mallopt(libc::M_ARENA_MAX, ARENAS) == 1 }
}

/// Elsewhere the system allocator is left as it is.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn cap() -> bool {
    false
}

#[cfg(all(test, target_os = "linux", target_env = "gnu"))]
mod tests {
    #[test]
    fn glibc_takes_the_cap_unless_the_environment_chose_one() {
        let chosen = std::env::var_os("MALLOC_ARENA_MAX").is_some()
            || std::env::var("GLIBC_TUNABLES").is_ok_and(|t| t.contains("arena_max"));
        assert_eq!(super::cap(), !chosen);
    }
}
