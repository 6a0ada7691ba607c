//! The GRBL emulator over a real pseudo-terminal, as the driver will see it.

use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use std::fs::{File, OpenOptions};
use std::io::{Read, Write};
use std::os::fd::AsFd;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use vinescan_drivers::Clock;
use vinescan_protocol::config::Config;
use vinescan_simulator::{lock_world, GrblEmulator, GrblEmulatorConfig, GrblFault, SimRig};

fn link(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("vinescan-grbl-{}-{name}", std::process::id()))
}

struct Port {
    f: File,
    buf: Vec<u8>,
}

impl Port {
    fn open(path: &std::path::Path) -> Port {
        let f = OpenOptions::new()
            .read(true)
            .write(true)
            .open(path)
            .expect("open the pty");
        let mut t = tcgetattr(&f).expect("termios");
        cfmakeraw(&mut t);
        tcsetattr(&f, SetArg::TCSANOW, &t).expect("raw");
        Port { f, buf: Vec::new() }
    }

    fn send(&mut self, b: &[u8]) {
        self.f.write_all(b).expect("write");
    }

    /// Reads until `want` appears; returns everything up to and including it.
    fn until(&mut self, want: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            let text = String::from_utf8_lossy(&self.buf).into_owned();
            if let Some(i) = text.find(want) {
                let end = i + want.len();
                let got = text[..end].to_string();
                self.buf.drain(..end);
                return got;
            }
            assert!(
                Instant::now() < deadline,
                "no {want:?} within 5 s; got {text:?}"
            );
            let mut fds = [PollFd::new(self.f.as_fd(), PollFlags::POLLIN)];
            let _ = poll(&mut fds, PollTimeout::from(50u16));
            if fds[0]
                .revents()
                .is_some_and(|r| r.contains(PollFlags::POLLIN))
            {
                let mut b = [0u8; 512];
                match self.f.read(&mut b) {
                    Ok(n) => self.buf.extend_from_slice(&b[..n]),
                    Err(e) => panic!("read: {e}"),
                }
            }
        }
    }

    /// Polls `?` until the report starts with `prefix`; returns it.
    fn poll_status(&mut self, prefix: &str) -> String {
        let deadline = Instant::now() + Duration::from_secs(5);
        loop {
            self.send(b"?");
            let r = self.until(">\r\n");
            let r = r.trim_start_matches(|c| c != '<').to_string();
            if r.starts_with(prefix) {
                return r;
            }
            assert!(Instant::now() < deadline, "never {prefix}; last {r}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

fn rig(time_scale: f64) -> SimRig {
    let mut cfg = Config::with_rig("sim");
    cfg.sim.time_scale = time_scale;
    SimRig::from_config(&cfg).expect("rig")
}

#[test]
fn streams_moves_and_survives_reopen() {
    let rig = rig(0.05);
    let cfg = GrblEmulatorConfig::new(link("stream"));
    let t0 = rig.clock.now();
    let emu = GrblEmulator::start(&cfg, rig.world(), rig.clock.clone()).expect("start");
    let mut p = Port::open(emu.path());
    p.send(&[0x18]);
    p.until("Grbl 1.1h ['$' for help]\r\n[MSG:'$H'|'$X' to unlock]\r\n");
    p.send(b"$X\n");
    p.until("[MSG:Caution: Unlocked]\r\nok\r\n");
    p.send(b"G90G1X-1300Y-1350F6000\nG1X-1200\nG1Y-1300\n");
    p.until("ok\r\nok\r\nok\r\n");
    p.poll_status("<Run|");
    let idle = p.poll_status("<Idle|");
    assert!(
        idle.starts_with("<Idle|MPos:-1200.000,-1300.000,0.000|"),
        "{idle}"
    );
    let at = lock_world(&rig.world()).gantry_position();
    assert!(
        (at.x_mm - 200.0).abs() < 1e-9 && (at.y_mm - 100.0).abs() < 1e-9,
        "{at:?}"
    );
    // ≈ 1.57 + 1.5 + 1.0 s of motion on the rig clock.
    let sim = rig.clock.now().since(t0);
    assert!(sim > Duration::from_secs(4), "{sim:?}");
    drop(p);
    let mut p = Port::open(emu.path());
    p.send(b"$G\n");
    p.until("[GC:G1 G54 G17 G21 G90 G94 M5 M9 T0 F6000 S0]\r\nok\r\n");
    p.poll_status("<Idle|MPos:-1200.000,-1300.000");
    let path = emu.path().to_path_buf();
    emu.stop();
    assert!(std::fs::symlink_metadata(&path).is_err(), "symlink removed");
}

#[test]
fn hang_up_closes_the_port_and_serves_again() {
    let rig = rig(0.0);
    let cfg = GrblEmulatorConfig::new(link("hangup"));
    let emu = GrblEmulator::start(&cfg, rig.world(), rig.clock.clone()).expect("start");
    let mut p = Port::open(emu.path());
    p.send(b"$X\n");
    p.until("ok\r\n");
    emu.inject(GrblFault::HangUp {
        after_lines: 0,
        reopen: true,
    });
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        let mut b = [0u8; 64];
        match p.f.read(&mut b) {
            Ok(0) | Err(_) => break,
            Ok(_) => assert!(Instant::now() < deadline, "no hang-up"),
        }
    }
    drop(p);
    let mut p = Port::open(emu.path());
    p.poll_status("<Alarm|");
}

#[test]
fn stale_symlink_replaced_regular_file_refused() {
    let rig = rig(0.0);
    let stale = link("stale");
    let _ = std::fs::remove_file(&stale);
    std::os::unix::fs::symlink("/nonexistent/pts", &stale).expect("symlink");
    let emu = GrblEmulator::start(
        &GrblEmulatorConfig::new(&stale),
        rig.world(),
        rig.clock.clone(),
    )
    .expect("replaces a stale symlink");
    drop(emu);
    let file = link("file");
    std::fs::write(&file, b"keep me").expect("write");
    let e = GrblEmulator::start(
        &GrblEmulatorConfig::new(&file),
        rig.world(),
        rig.clock.clone(),
    )
    .expect_err("refuses a regular file");
    assert!(e.to_string().contains("not a symlink"), "{e}");
    assert_eq!(std::fs::read(&file).expect("still there"), b"keep me");
    let _ = std::fs::remove_file(&file);
    let mut bad = GrblEmulatorConfig::new(link("bad"));
    bad.max_rate_mm_min[0] = 0.0;
    let e = GrblEmulator::start(&bad, rig.world(), rig.clock.clone()).expect_err("invalid");
    assert!(
        e.to_string().contains("emulators.grbl.max_rate_mm_min[0]"),
        "{e}"
    );
}

#[test]
fn reset_on_open_sends_the_banner_to_each_client() {
    let rig = rig(0.0);
    let mut cfg = GrblEmulatorConfig::new(link("reset-on-open"));
    cfg.reset_on_open = true;
    cfg.homing = false;
    cfg.soft_limits = false;
    let emu = GrblEmulator::start(&cfg, rig.world(), rig.clock.clone()).expect("start");
    for _ in 0..2 {
        let mut p = Port::open(emu.path());
        // The reset happens when the server sees the client, at the latest on its
        // first byte.
        p.send(b"\n");
        p.until("Grbl 1.1h ['$' for help]\r\n");
        p.poll_status("<Idle|");
        drop(p);
        // The server notices a close by polling (every 5 ms); a re-open faster than
        // that is the same session to it.
        std::thread::sleep(Duration::from_millis(30));
    }
}

#[test]
fn a_sender_ignoring_the_budget_loses_bytes() {
    let rig = rig(0.001);
    let emu = GrblEmulator::start(
        &GrblEmulatorConfig::new(link("overflow")),
        rig.world(),
        rig.clock.clone(),
    )
    .expect("start");
    let mut p = Port::open(emu.path());
    p.send(b"$X\n");
    p.until("ok\r\n");
    // 30 lines of 13 bytes at once: 15 planner blocks, one line waiting for room, 127
    // bytes in the RX buffer (9 lines and a piece), the rest lost.
    // (Alternate targets of one length: GRBL drops a block that moves nothing.)
    let burst: String = (0..30)
        .map(|i| {
            if i % 2 == 0 {
                "G1X-1000F100\n"
            } else {
                "G1X-1001F100\n"
            }
        })
        .collect();
    p.send(burst.as_bytes());
    // 400 mm at 100 mm/min: 240 s of rig time, 0.24 s real; then the rest at once.
    std::thread::sleep(Duration::from_secs(1));
    // The piece of line left in the buffer joins the next line: `G1X-1000F1$G`.
    p.send(b"$G\n");
    let all = p.until("error:1\r\n");
    assert_eq!(all.matches("ok\r\n").count(), 25, "{all}");
    p.poll_status("<Idle|MPos:-1000.000,-1400.000");
}
