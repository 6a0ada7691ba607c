//! The pty server: one OS thread owning the pseudo-terminal's master and the
//! [`GrblCore`], polling the master, feeding bytes in, playing simulated time and
//! publishing the carriage into the world.

use super::config::GrblEmulatorConfig;
use super::core::{Event, GrblCore};
use super::faults::GrblFault;
use crate::clock::SimClock;
use crate::world::{self, SharedWorld};
use crate::{SimError, MOTION_STEP};
use nix::errno::Errno;
use nix::fcntl::{fcntl, FcntlArg, OFlag};
use nix::poll::{poll, PollFd, PollFlags, PollTimeout};
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use std::fs::File;
use std::io::{ErrorKind as IoKind, Read, Write};
use std::os::fd::{AsFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex, PoisonError};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
use vinescan_protocol::capture::Position;

/// Most bytes kept for a client that does not read; more are dropped.
const MAX_PENDING_OUT: usize = 1 << 16;
/// Poll period while nothing moves (real time).
const IDLE_POLL: Duration = Duration::from_millis(5);

fn pty_err(path: &Path, reason: impl std::fmt::Display) -> SimError {
    SimError::Pty {
        path: path.display().to_string(),
        reason: reason.to_string(),
    }
}

/// One pseudo-terminal with its slave symlinked at `link`.
#[derive(Debug)]
struct Pty {
    master: File,
    slave_name: PathBuf,
    link: PathBuf,
}

impl Pty {
    fn open(link: &Path) -> Result<Pty, SimError> {
        let r = nix::pty::openpty(None, None).map_err(|e| pty_err(link, e))?;
        let mut t = tcgetattr(&r.slave).map_err(|e| pty_err(link, e))?;
        cfmakeraw(&mut t);
        tcsetattr(&r.slave, SetArg::TCSANOW, &t).map_err(|e| pty_err(link, e))?;
        let slave_name = nix::unistd::ttyname(&r.slave).map_err(|e| pty_err(link, e))?;
        fcntl(&r.master, FcntlArg::F_SETFL(OFlag::O_NONBLOCK)).map_err(|e| pty_err(link, e))?;
        match std::fs::symlink_metadata(link) {
            Ok(m) if !m.file_type().is_symlink() => {
                return Err(pty_err(
                    link,
                    "exists and is not a symlink; refusing to replace it",
                ))
            }
            Ok(_) => {}
            Err(e) if e.kind() == IoKind::NotFound => {}
            Err(e) => return Err(pty_err(link, e)),
        }
        // Symlink beside it, then rename over: a client re-opening the path never
        // finds it missing.
        let mut tmp = link.as_os_str().to_owned();
        tmp.push(format!(".{}.tmp", std::process::id()));
        let tmp = PathBuf::from(tmp);
        let _ = std::fs::remove_file(&tmp);
        std::os::unix::fs::symlink(&slave_name, &tmp).map_err(|e| pty_err(link, e))?;
        if let Err(e) = std::fs::rename(&tmp, link) {
            let _ = std::fs::remove_file(&tmp);
            return Err(pty_err(link, e));
        }
        // The slave is closed: the master reports POLLHUP until a client opens it.
        drop::<OwnedFd>(r.slave);
        Ok(Pty {
            master: File::from(r.master),
            slave_name,
            link: link.to_path_buf(),
        })
    }

    /// Removes the symlink if it still points at this pty.
    fn unlink(&self) {
        if std::fs::read_link(&self.link).is_ok_and(|t| t == self.slave_name) {
            let _ = std::fs::remove_file(&self.link);
        }
    }
}

#[derive(Debug, Default)]
struct Shared {
    stop: AtomicBool,
    inject: Mutex<Vec<GrblFault>>,
    /// When the last feed hold (`!`) or soft reset (0x18) arrived from the client.
    stop_byte_at: Mutex<Option<Instant>>,
}

/// A GRBL 1.1 controller served on a pseudo-terminal (see the [module docs](super)).
#[derive(Debug)]
pub struct GrblEmulator {
    path: PathBuf,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
}

impl GrblEmulator {
    /// Validates `cfg`, creates the pty, symlinks its slave at `cfg.pty` (replacing a
    /// stale symlink, refusing a regular file), and serves it from an OS thread. The
    /// carriage starts where `world` has the gantry. Returns once serving.
    pub fn start(
        cfg: &GrblEmulatorConfig,
        world: SharedWorld,
        clock: Arc<SimClock>,
    ) -> Result<GrblEmulator, SimError> {
        cfg.validate().map_err(|e| SimError::Config {
            key: e.key,
            reason: e.reason,
        })?;
        let time_scale = cfg.time_scale.unwrap_or_else(|| clock.time_scale());
        let p = world::lock(&world).gantry_position();
        let core = GrblCore::new(cfg, [p.x_mm + cfg.origin_mm[0], p.y_mm + cfg.origin_mm[1]]);
        let pty = Pty::open(&cfg.pty)?;
        let shared = Arc::new(Shared::default());
        let server = Server {
            cfg: cfg.clone(),
            core,
            pty: Some(pty),
            world,
            clock,
            time_scale,
            shared: Arc::clone(&shared),
            connected: false,
            out: Vec::new(),
        };
        let thread = std::thread::Builder::new()
            .name("grbl-emulator".into())
            .spawn(move || server.run())
            .map_err(|e| pty_err(&cfg.pty, e))?;
        Ok(GrblEmulator {
            path: cfg.pty.clone(),
            shared,
            thread: Some(thread),
        })
    }

    /// For `vinescan sim grbl --pty PATH`: serves with its own world (default
    /// `[sim.world]`, seed 0) and clock (`cfg.time_scale`, default 1 = real time).
    pub fn standalone(cfg: &GrblEmulatorConfig) -> Result<GrblEmulator, SimError> {
        let clock = Arc::new(SimClock::starting_now(cfg.time_scale.unwrap_or(1.0)));
        let world: SharedWorld = Arc::new(Mutex::new(world::World::new(
            &vinescan_protocol::config::WorldConfig::default(),
            0,
            vinescan_drivers::Clock::now(clock.as_ref()),
        )));
        GrblEmulator::start(cfg, world, clock)
    }

    /// Blocks for as long as the emulator serves, i.e. for ever (the thread only ends on
    /// [`GrblEmulator::stop`], which `wait` takes away): for `vinescan sim grbl`, which
    /// serves until the process is killed.
    pub fn wait(mut self) {
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }

    /// Where the slave is symlinked.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Injects `fault` (armed after its `after_lines` more lines; 0 = at once, on the
    /// server's next turn, within a few milliseconds).
    pub fn inject(&self, fault: GrblFault) {
        self.shared
            .inject
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .push(fault);
    }

    /// When the last feed hold (`!`) or soft reset (0x18) was read from the client: the
    /// moment a stop reached the controller, for latency measurements.
    pub fn last_stop_byte_at(&self) -> Option<Instant> {
        *self
            .shared
            .stop_byte_at
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
    }

    /// Stops serving and removes the symlink.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for GrblEmulator {
    fn drop(&mut self) {
        self.shutdown();
    }
}

struct Server {
    cfg: GrblEmulatorConfig,
    core: GrblCore,
    pty: Option<Pty>,
    world: SharedWorld,
    clock: Arc<SimClock>,
    time_scale: f64,
    shared: Arc<Shared>,
    connected: bool,
    out: Vec<u8>,
}

impl Server {
    fn run(mut self) {
        let mut last = Instant::now();
        while !self.shared.stop.load(Ordering::Acquire) {
            let faults: Vec<GrblFault> = std::mem::take(
                &mut *self
                    .shared
                    .inject
                    .lock()
                    .unwrap_or_else(PoisonError::into_inner),
            );
            for f in faults {
                self.core.inject(f);
            }
            self.serve_io();
            let now = Instant::now();
            let real = now.duration_since(last);
            last = now;
            let sim = if self.time_scale > 0.0 {
                real.div_f64(self.time_scale).min(Duration::from_secs(60))
            } else if self.core.busy() {
                MOTION_STEP
            } else {
                Duration::ZERO
            };
            self.play(sim);
            self.flush_out();
            for e in self.core.take_events() {
                let Event::HangUp { reopen } = e;
                self.hang_up(reopen);
            }
        }
        if let Some(p) = self.pty.take() {
            p.unlink();
        }
    }

    /// Plays `sim` of simulated time in motion steps, publishing each.
    fn play(&mut self, sim: Duration) {
        if !self.core.busy() {
            // Nothing moves: only the timers see the time.
            self.core.advance(sim);
            return;
        }
        let mut left = sim;
        while !left.is_zero() {
            let step = left.min(MOTION_STEP);
            left -= step;
            let moving = self.core.moving();
            self.core.advance(step);
            if moving {
                self.clock.sim_advance_now(step);
                let m = self.core.machine_position();
                world::lock(&self.world).set_gantry_position(Position::new(
                    m[0] - self.cfg.origin_mm[0],
                    m[1] - self.cfg.origin_mm[1],
                ));
            }
        }
    }

    /// Waits for input up to one poll period and feeds it to the core.
    fn serve_io(&mut self) {
        let Some(pty) = &mut self.pty else {
            std::thread::sleep(IDLE_POLL);
            return;
        };
        let wait = if self.core.busy() {
            if self.time_scale > 0.0 {
                MOTION_STEP.mul_f64(self.time_scale).min(IDLE_POLL)
            } else {
                Duration::ZERO
            }
        } else {
            IDLE_POLL
        };
        let ms = u16::try_from(wait.as_millis()).unwrap_or(u16::MAX);
        let mut flags = PollFlags::POLLIN;
        if !self.out.is_empty() {
            flags |= PollFlags::POLLOUT;
        }
        let mut fds = [PollFd::new(pty.master.as_fd(), flags)];
        let revents = match poll(&mut fds, PollTimeout::from(ms)) {
            Ok(_) => fds[0].revents().unwrap_or(PollFlags::empty()),
            Err(_) => PollFlags::empty(),
        };
        if revents.contains(PollFlags::POLLHUP) {
            // No client has the slave open.
            self.connected = false;
            self.out.clear();
            std::thread::sleep(wait.max(Duration::from_millis(1)));
            return;
        }
        if !self.connected {
            self.connected = true;
            if self.cfg.reset_on_open {
                self.core.receive(&[0x18]);
            }
        }
        if revents.contains(PollFlags::POLLIN) {
            let mut buf = [0u8; 512];
            match pty.master.read(&mut buf) {
                Ok(n) if n > 0 => {
                    if buf[..n].iter().any(|&b| b == b'!' || b == 0x18) {
                        *self
                            .shared
                            .stop_byte_at
                            .lock()
                            .unwrap_or_else(PoisonError::into_inner) = Some(Instant::now());
                    }
                    self.core.receive(&buf[..n]);
                }
                Ok(_) => {}
                Err(e) if e.raw_os_error() == Some(Errno::EIO as i32) => self.connected = false,
                Err(_) => {}
            }
        }
    }

    fn flush_out(&mut self) {
        let new = self.core.take_output();
        if !self.connected {
            return;
        }
        self.out.extend_from_slice(&new);
        if self.out.len() > MAX_PENDING_OUT {
            let cut = self.out.len() - MAX_PENDING_OUT;
            self.out.drain(..cut);
        }
        let Some(pty) = &mut self.pty else {
            self.out.clear();
            return;
        };
        while !self.out.is_empty() {
            match pty.master.write(&self.out) {
                Ok(0) => break,
                Ok(n) => {
                    self.out.drain(..n);
                }
                Err(e) if e.kind() == IoKind::Interrupted => {}
                Err(_) => break,
            }
        }
    }

    fn hang_up(&mut self, reopen: bool) {
        self.connected = false;
        self.out.clear();
        let old = self.pty.take();
        if reopen {
            // The new pty takes the symlink over first; a failure leaves the port
            // dead, like a fault that does not come back.
            self.pty = Pty::open(&self.cfg.pty).ok();
            self.core.power_up();
        }
        if let Some(p) = old {
            // A no-op when the new pty has the symlink.
            p.unlink();
        }
        // Dropping the old master hangs the client up.
    }
}
