//! A conformance suite for driver authors: behaviour every implementation of these traits
//! must show, checked through the traits alone. The simulator runs it in its tests; each
//! real driver runs it against its device emulator (and against hardware when hardware
//! tests are enabled), so the daemon can rely on the same contract whatever the `kind`.
//!
//! Each check returns a [`Nonconformance`] naming the rule that failed instead of
//! panicking, so a driver's test can report it with its own context.

use crate::{
    AcquisitionSetup, Clock, Daq, DepthCamera, EnvSensor, ErrorKind, Fan, Gantry, GantryState,
    GantryStatus,
};
use std::time::Duration;
use vinescan_protocol::capture::Position;
use vinescan_protocol::waveform::{frame_has_shape, Waveform};

/// A rule of the trait contract that an implementation broke.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{device} does not conform: {rule}")]
pub struct Nonconformance {
    /// The device (from its `info()`).
    pub device: String,
    /// The rule, in words, with what was seen.
    pub rule: String,
}

fn fail<T>(device: &str, rule: impl Into<String>) -> Result<T, Nonconformance> {
    Err(Nonconformance {
        device: device.to_owned(),
        rule: rule.into(),
    })
}

/// Gantry contract: after opening, homing ends idle; a move inside the travel returns
/// only once idle at the target (within `tolerance_mm`) and `status` agrees; a target
/// outside the travel is refused with `limit_violation` without moving; a hold during a
/// move (seen under way through `watch_status`) stops the carriage short of the target in
/// `Hold { complete: true }`, the position stays put while held, and `cycle_resume` then
/// takes the pending move to its target; `hold` is idempotent.
///
/// The far move of the hold check crosses about 60 % of the travel at `feed_mm_min`:
/// choose a feed at which it takes a good fraction of a second at least.
pub async fn check_gantry(
    g: &dyn Gantry,
    feed_mm_min: f64,
    tolerance_mm: f64,
) -> Result<(), Nonconformance> {
    let name = format!("gantry ({})", g.info().kind);
    let t = g.travel();
    if !(t.x_min_mm < t.x_max_mm && t.y_min_mm < t.y_max_mm) {
        return fail(&name, format!("travel must be a non-empty box, got {t:?}"));
    }
    g.open().await.map_err(nonconf(&name))?;
    let home = g.home().await.map_err(|e| Nonconformance {
        device: name.clone(),
        rule: format!("home failed: {e}"),
    })?;
    let s = g.status().await.map_err(|e| Nonconformance {
        device: name.clone(),
        rule: format!("status failed: {e}"),
    })?;
    if s.state != GantryState::Idle {
        return fail(
            &name,
            format!("after homing the state must be idle, got {:?}", s.state),
        );
    }
    if s.position.distance_to(&home) > tolerance_mm {
        return fail(
            &name,
            format!("home returned {home} but status reports {}", s.position),
        );
    }
    let target = Position::new(
        t.x_min_mm + 0.37 * (t.x_max_mm - t.x_min_mm),
        t.y_min_mm + 0.61 * (t.y_max_mm - t.y_min_mm),
    );
    let reached = g
        .move_to(target, feed_mm_min)
        .await
        .map_err(|e| Nonconformance {
            device: name.clone(),
            rule: format!("a move inside the travel failed: {e}"),
        })?;
    if reached.distance_to(&target) > tolerance_mm {
        return fail(
            &name,
            format!("move_to({target}) returned {reached}, not the target"),
        );
    }
    let s = g.status().await.map_err(|e| Nonconformance {
        device: name.clone(),
        rule: format!("status failed: {e}"),
    })?;
    if s.state != GantryState::Idle || s.position.distance_to(&target) > tolerance_mm {
        return fail(
            &name,
            format!("after move_to returned, status must be idle at the target, got {s:?}"),
        );
    }
    let outside = Position::new(t.x_max_mm + 10.0, target.y_mm);
    match g.move_to(outside, feed_mm_min).await {
        Ok(p) => {
            return fail(
                &name,
                format!("a target outside the travel must be refused, moved to {p}"),
            )
        }
        Err(e) if e.kind != ErrorKind::LimitViolation => {
            return fail(
                &name,
                format!(
                    "a target outside the travel must be limit_violation, got {}",
                    e.kind
                ),
            )
        }
        Err(_) => {}
    }
    let s = g.status().await.map_err(|e| Nonconformance {
        device: name.clone(),
        rule: format!("status failed: {e}"),
    })?;
    if s.position.distance_to(&target) > tolerance_mm {
        return fail(
            &name,
            format!(
                "a refused move must not move the carriage, now at {}",
                s.position
            ),
        );
    }
    let far = Position::new(
        t.x_min_mm + 0.9 * (t.x_max_mm - t.x_min_mm),
        t.y_min_mm + 0.1 * (t.y_max_mm - t.y_min_mm),
    );
    check_hold(g, &name, target, far, feed_mm_min, tolerance_mm).await?;
    for _ in 0..2 {
        g.hold().await.map_err(|e| Nonconformance {
            device: name.clone(),
            rule: format!("hold must be idempotent: {e}"),
        })?;
    }
    Ok(())
}

/// Bound on each wait of the hold check: the move getting under way, the carriage
/// coming to rest, the resumed move ending.
const MOTION_WITHIN: Duration = Duration::from_secs(120);

/// How long a held carriage is watched for creeping.
const HELD_FOR: Duration = Duration::from_millis(200);

/// What ended a wait on the status watch.
enum Seen {
    /// The watch showed a status the wait was for.
    Status(GantryStatus),
    /// The move future completed first.
    MoveEnded(Result<Position, crate::DeviceError>),
    /// Neither within the bound.
    TimedOut,
    /// The driver dropped the watch's sender.
    Closed,
}

/// Polls the pending move alongside the status watch until the watch shows a status
/// `wanted` accepts, the move ends, or `limit` passes.
async fn until<F>(
    mv: &mut F,
    status: &mut tokio::sync::watch::Receiver<GantryStatus>,
    limit: Duration,
    wanted: impl Fn(&GantryStatus) -> bool,
) -> Seen
where
    F: std::future::Future<Output = Result<Position, crate::DeviceError>> + Unpin,
{
    let deadline = tokio::time::sleep(limit);
    tokio::pin!(deadline);
    loop {
        {
            let s = status.borrow_and_update();
            if wanted(&s) {
                return Seen::Status(s.clone());
            }
        }
        tokio::select! {
            biased;
            r = &mut *mv => return Seen::MoveEnded(r),
            c = status.changed() => if c.is_err() {
                return Seen::Closed;
            },
            _ = &mut deadline => return Seen::TimedOut,
        }
    }
}

/// The hold part of [`check_gantry`]: from idle at `from`, a move to `to` is held once
/// under way, must stop short and stay put, and is then resumed to its end.
async fn check_hold(
    g: &dyn Gantry,
    name: &str,
    from: Position,
    to: Position,
    feed_mm_min: f64,
    tolerance_mm: f64,
) -> Result<(), Nonconformance> {
    let mut status = g.watch_status();
    let mut mv = g.move_to(to, feed_mm_min);
    let under_way = |s: &GantryStatus| {
        s.state == GantryState::Moving && s.position.distance_to(&from) > tolerance_mm
    };
    match until(&mut mv, &mut status, MOTION_WITHIN, under_way).await {
        Seen::Status(_) => {}
        Seen::MoveEnded(r) => {
            return fail(
                name,
                format!(
                    "watch_status must show a move to {to} under way (Moving, away from \
                     {from}) before it ends; it ended with {r:?}"
                ),
            )
        }
        Seen::TimedOut => {
            return fail(
                name,
                format!("watch_status showed no move to {to} under way within {MOTION_WITHIN:?}"),
            )
        }
        Seen::Closed => return fail(name, "the status watch closed"),
    }
    g.hold().await.map_err(|e| Nonconformance {
        device: name.to_owned(),
        rule: format!("hold during a move failed: {e}"),
    })?;
    let rest = |s: &GantryStatus| s.state == GantryState::Hold { complete: true };
    let held = match until(&mut mv, &mut status, MOTION_WITHIN, rest).await {
        Seen::Status(s) => s,
        Seen::MoveEnded(Ok(p)) => {
            return fail(
                name,
                format!(
                    "a hold during a move must stop it short of the target; the move reached {p}"
                ),
            )
        }
        Seen::MoveEnded(Err(e)) => {
            return fail(
                name,
                format!("a hold must keep the pending move alive (until resume), it failed: {e}"),
            )
        }
        Seen::TimedOut => {
            return fail(
                name,
                format!(
                    "after hold the status must reach Hold {{ complete: true }} within \
                     {MOTION_WITHIN:?}, it is {:?}",
                    status.borrow().state
                ),
            )
        }
        Seen::Closed => return fail(name, "the status watch closed"),
    };
    if held.position.distance_to(&to) <= tolerance_mm {
        return fail(
            name,
            format!(
                "a hold during a move must stop it short of the target {to}, held at {}",
                held.position
            ),
        );
    }
    match until(&mut mv, &mut status, HELD_FOR, |_| false).await {
        Seen::TimedOut => {}
        Seen::MoveEnded(r) => {
            return fail(
                name,
                format!("a held move must not end before cycle_resume, ended with {r:?}"),
            )
        }
        Seen::Status(_) | Seen::Closed => return fail(name, "the status watch closed"),
    }
    let s = g.status().await.map_err(|e| Nonconformance {
        device: name.to_owned(),
        rule: format!("status while held failed: {e}"),
    })?;
    if s.state != (GantryState::Hold { complete: true })
        || s.position.distance_to(&held.position) > tolerance_mm
    {
        return fail(
            name,
            format!(
                "the position must stay put while held at {}, status after {HELD_FOR:?}: {s:?}",
                held.position
            ),
        );
    }
    g.cycle_resume().await.map_err(|e| Nonconformance {
        device: name.to_owned(),
        rule: format!("cycle_resume failed: {e}"),
    })?;
    match tokio::time::timeout(MOTION_WITHIN, &mut mv).await {
        Ok(Ok(p)) if p.distance_to(&to) <= tolerance_mm => Ok(()),
        Ok(Ok(p)) => fail(
            name,
            format!("after cycle_resume the held move must end at {to}, it ended at {p}"),
        ),
        Ok(Err(e)) => fail(
            name,
            format!("after cycle_resume the held move must end at {to}, it failed: {e}"),
        ),
        Err(_) => fail(
            name,
            format!("after cycle_resume the held move did not end within {MOTION_WITHIN:?}"),
        ),
    }
}

fn nonconf(device: &str) -> impl Fn(crate::DeviceError) -> Nonconformance + '_ {
    move |e| Nonconformance {
        device: device.to_owned(),
        rule: e.to_string(),
    }
}

fn expect_kind<T: std::fmt::Debug>(
    device: &str,
    what: &str,
    r: Result<T, crate::DeviceError>,
    kind: ErrorKind,
) -> Result<(), Nonconformance> {
    match r {
        Ok(v) => fail(
            device,
            format!("{what} must fail with {kind}, returned {v:?}"),
        ),
        Err(e) if e.kind != kind => fail(
            device,
            format!("{what} must fail with {kind}, got {}: {e}", e.kind),
        ),
        Err(_) => Ok(()),
    }
}

/// DAQ contract: opening gives an unconfigured board, on which an acquisition is
/// `invalid_argument`; a setup the board cannot make is `invalid_argument`, and so is a
/// waveform that does not fit the setup; the capabilities agree with `configure`; after
/// a valid `configure` and `load_waveform`, every acquisition has the configured shape,
/// rate and a positive scale, successive acquisitions are stamped at least one record
/// duration apart, and an acquisition cancelled half-way leaves the board ready for the
/// next one; `reset` forgets the setup.
pub async fn check_daq(
    d: &mut dyn Daq,
    setup: &AcquisitionSetup,
    impossible: &AcquisitionSetup,
    waveform: &Waveform,
) -> Result<(), Nonconformance> {
    let name = format!("daq ({})", d.info().kind);
    let err = nonconf(&name);
    d.open().await.map_err(&err)?;
    expect_kind(
        &name,
        "an acquisition before configure",
        d.acquire().await.map(|f| f.samples.len()),
        ErrorKind::InvalidArgument,
    )?;
    let caps = d.capabilities();
    if caps.check(impossible).is_ok() {
        return fail(
            &name,
            format!("capabilities must refuse the impossible setup {impossible:?}"),
        );
    }
    if let Err((key, why)) = caps.check(setup) {
        return fail(
            &name,
            format!("capabilities must accept the valid setup: {key}: {why}"),
        );
    }
    expect_kind(
        &name,
        "configure with an impossible setup",
        d.configure(impossible).await,
        ErrorKind::InvalidArgument,
    )?;
    d.configure(setup).await.map_err(&err)?;
    let mut wrong = waveform.clone();
    wrong.sample_rate_hz *= 2.0;
    expect_kind(
        &name,
        "a waveform at another rate than the DAC's",
        d.load_waveform(&wrong).await,
        ErrorKind::InvalidArgument,
    )?;
    d.load_waveform(waveform).await.map_err(&err)?;
    let record =
        Duration::try_from_secs_f64(setup.samples_per_channel as f64 / setup.adc_sample_rate_hz)
            .unwrap_or(Duration::MAX);
    let mut last = None;
    for i in 0..4 {
        if i == 2 {
            // Cancel an acquisition half-way (at its first await): the next one works.
            let cancelled = tokio::time::timeout(Duration::ZERO, d.acquire()).await;
            drop(cancelled);
        }
        let f = d.acquire().await.map_err(|e| Nonconformance {
            device: name.clone(),
            rule: format!("acquisition {i} failed: {e}"),
        })?;
        if !frame_has_shape(&f, setup.adc_channels, setup.samples_per_channel) {
            return fail(
                &name,
                format!(
                    "a record must be {} × {}, got {} × {} ({} values)",
                    setup.adc_channels,
                    setup.samples_per_channel,
                    f.channel_count,
                    f.samples_per_channel,
                    f.samples.len()
                ),
            );
        }
        if (f.sample_rate_hz - setup.adc_sample_rate_hz).abs() > 1e-6 * setup.adc_sample_rate_hz {
            return fail(
                &name,
                format!(
                    "records must carry the configured rate, got {} Hz",
                    f.sample_rate_hz
                ),
            );
        }
        if !(f.volts_per_count.is_finite() && f.volts_per_count > 0.0) {
            return fail(
                &name,
                format!(
                    "volts_per_count must be positive, got {}",
                    f.volts_per_count
                ),
            );
        }
        if let Some(prev) = last {
            if f.acquired_at.since(prev) < record {
                return fail(
                    &name,
                    format!(
                        "acquisitions must be at least one record ({record:?}) apart on the clock"
                    ),
                );
            }
        }
        last = Some(f.acquired_at);
    }
    d.reset().await.map_err(&err)?;
    expect_kind(
        &name,
        "an acquisition after reset",
        d.acquire().await.map(|f| f.samples.len()),
        ErrorKind::InvalidArgument,
    )?;
    d.close().await.map_err(&err)?;
    d.close().await.map_err(|e| Nonconformance {
        device: name.clone(),
        rule: format!("close must be idempotent: {e}"),
    })?;
    Ok(())
}

/// Camera contract: a capture has the advertised intrinsics and complete depth,
/// confidence and (if present) colour and infrared planes; no depth where confidence is 0 is allowed,
/// depth without confidence is not; every frame was exposed after its call began, also
/// after a cancelled capture.
pub async fn check_camera(
    c: &mut dyn DepthCamera,
    clock: &dyn Clock,
) -> Result<(), Nonconformance> {
    let name = format!("camera ({})", c.info().kind);
    c.open().await.map_err(nonconf(&name))?;
    let mode = c.mode();
    if !c.modes().contains(&mode) {
        return fail(
            &name,
            format!("the current mode {mode} must be one of the modes it lists"),
        );
    }
    let cal = c.calibration();
    let k = cal.depth.intrinsics;
    if (k.width, k.height) != (mode.width, mode.height) {
        return fail(
            &name,
            format!(
                "the depth intrinsics are {}x{}, the mode {mode}",
                k.width, k.height
            ),
        );
    }
    for i in 0..3 {
        if i == 1 {
            drop(tokio::time::timeout(Duration::ZERO, c.capture()).await);
        }
        let called = clock.now();
        let f = c.capture().await.map_err(|e| Nonconformance {
            device: name.clone(),
            rule: format!("capture failed: {e}"),
        })?;
        if f.acquired_at < called {
            return fail(
                &name,
                format!(
                    "a frame must be exposed after the call began: stamped {:?} before it",
                    called.since(f.acquired_at)
                ),
            );
        }
        check_frame(&name, &k, &f)?;
        if f.distortion != cal.depth.distortion
            || f.color.as_ref().map(|c| (c.intrinsics, c.distortion))
                != cal.color.map(|c| (c.intrinsics, c.distortion))
        {
            return fail(&name, "a frame must carry the camera's calibration");
        }
    }
    Ok(())
}

fn check_frame(
    name: &str,
    k: &vinescan_protocol::capture::Intrinsics,
    f: &vinescan_protocol::capture::DepthFrame,
) -> Result<(), Nonconformance> {
    let n = k.width as usize * k.height as usize;
    if f.intrinsics != *k {
        return fail(name, "a frame must carry the camera's intrinsics");
    }
    if f.depth.len() != n || f.confidence.len() != n {
        return fail(
            name,
            format!(
                "depth and confidence must be {n} pixels, got {} and {}",
                f.depth.len(),
                f.confidence.len()
            ),
        );
    }
    if !(f.depth_unit_mm.is_finite() && f.depth_unit_mm > 0.0) {
        return fail(
            name,
            format!("depth_unit_mm must be positive, got {}", f.depth_unit_mm),
        );
    }
    if f.depth
        .iter()
        .zip(&f.confidence)
        .any(|(d, c)| *d != 0 && *c == 0)
    {
        return fail(name, "a pixel with depth must have non-zero confidence");
    }
    if let Some(col) = &f.color {
        let m = col.intrinsics.width as usize * col.intrinsics.height as usize * 3;
        if col.rgb.len() != m {
            return fail(
                name,
                format!("colour must be {m} bytes, got {}", col.rgb.len()),
            );
        }
    }
    if let Some(ir) = &f.ir {
        let m = ir.width as usize * ir.height as usize;
        if m == 0 || ir.mono16.len() != m {
            return fail(
                name,
                format!(
                    "infrared must be {}x{} = {m} values (and not empty), got {}",
                    ir.width,
                    ir.height,
                    ir.mono16.len()
                ),
            );
        }
    }
    Ok(())
}

/// Environment-sensor contract: a reading is a finite air temperature in −40…85 °C and,
/// if present, a humidity in 0…100 %.
pub async fn check_env(e: &mut dyn EnvSensor) -> Result<(), Nonconformance> {
    let name = format!("env ({})", e.info().kind);
    e.open().await.map_err(nonconf(&name))?;
    let r = e.read().await.map_err(|err| Nonconformance {
        device: name.clone(),
        rule: format!("read failed: {err}"),
    })?;
    if !(r.temperature_c.is_finite() && (-40.0..=85.0).contains(&r.temperature_c)) {
        return fail(
            &name,
            format!(
                "temperature must be a plausible air temperature, got {} °C",
                r.temperature_c
            ),
        );
    }
    if let Some(h) = r.relative_humidity_pct {
        if !(0.0..=100.0).contains(&h) {
            return fail(&name, format!("humidity must be 0..100 %, got {h}"));
        }
    }
    Ok(())
}

/// Fan contract: switching on and off succeeds, and switching to the current state is a
/// no-op that also succeeds.
pub async fn check_fan(f: &mut dyn Fan) -> Result<(), Nonconformance> {
    let name = format!("fan ({})", f.info().kind);
    f.open().await.map_err(nonconf(&name))?;
    for on in [true, true, false, false] {
        f.set_running(on).await.map_err(|e| Nonconformance {
            device: name.clone(),
            rule: format!("set_running({on}) failed: {e}"),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{DeviceError, DeviceInfo};
    use async_trait::async_trait;
    use vinescan_protocol::capture::Envelope;

    /// A gantry that goes wherever it is told: the suite must catch it.
    struct Reckless {
        status: tokio::sync::watch::Sender<GantryStatus>,
    }

    impl Reckless {
        fn new() -> Self {
            Self {
                status: tokio::sync::watch::Sender::new(GantryStatus {
                    state: GantryState::Idle,
                    position: Position::default(),
                }),
            }
        }

        fn go(&self, p: Position) -> Position {
            self.status.send_modify(|s| s.position = p);
            p
        }
    }

    #[async_trait]
    impl Gantry for Reckless {
        fn info(&self) -> DeviceInfo {
            DeviceInfo {
                role: "gantry".into(),
                kind: "reckless".into(),
                model: "m".into(),
                serial: None,
                firmware: None,
            }
        }
        fn travel(&self) -> Envelope {
            Envelope::default()
        }
        fn watch_status(&self) -> tokio::sync::watch::Receiver<GantryStatus> {
            self.status.subscribe()
        }
        async fn home(&self) -> Result<Position, DeviceError> {
            Ok(self.go(Position::default()))
        }
        async fn move_to(&self, t: Position, _f: f64) -> Result<Position, DeviceError> {
            Ok(self.go(t))
        }
        async fn status(&self) -> Result<GantryStatus, DeviceError> {
            Ok(self.status.borrow().clone())
        }
        async fn hold(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn cycle_resume(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn jog(&self, t: Position, _f: f64) -> Result<(), DeviceError> {
            self.go(t);
            Ok(())
        }
        async fn jog_cancel(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn set_work_offset(&self, _w: Position) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn open(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn unlock(&self) -> Result<(), DeviceError> {
            Ok(())
        }
        async fn reset(&self) -> Result<(), DeviceError> {
            Ok(())
        }
    }

    #[tokio::test]
    async fn a_gantry_ignoring_its_travel_does_not_conform() {
        let e = check_gantry(&Reckless::new(), 1000.0, 0.1)
            .await
            .unwrap_err();
        assert_eq!(e.device, "gantry (reckless)");
        assert!(e.rule.contains("outside the travel must be refused"), "{e}");
    }

    /// A camera that hands out a frame buffered before the call (taken while the gantry
    /// moved): the suite must catch it.
    struct Buffered {
        clock: std::sync::Arc<crate::SystemClock>,
    }

    #[async_trait]
    impl DepthCamera for Buffered {
        fn info(&self) -> DeviceInfo {
            DeviceInfo {
                role: "camera".into(),
                kind: "buffered".into(),
                model: "m".into(),
                serial: None,
                firmware: None,
            }
        }
        async fn open(&mut self) -> Result<(), DeviceError> {
            Ok(())
        }
        fn modes(&self) -> Vec<vinescan_protocol::capture::CameraMode> {
            vec![self.mode()]
        }
        fn mode(&self) -> vinescan_protocol::capture::CameraMode {
            vinescan_protocol::capture::CameraMode {
                width: 4,
                height: 2,
                fps: 30,
                format: vinescan_protocol::capture::DepthFormat::Z16Millimetres,
            }
        }
        fn calibration(&self) -> vinescan_protocol::capture::CameraCalibration {
            use vinescan_protocol::capture::*;
            CameraCalibration {
                depth: StreamCalibration {
                    intrinsics: Intrinsics::from_fov(4, 2, 60.0, 40.0),
                    distortion: Distortion::None,
                },
                color: None,
                depth_to_color: Extrinsics::IDENTITY,
            }
        }
        async fn capture(&mut self) -> Result<vinescan_protocol::capture::DepthFrame, DeviceError> {
            use vinescan_protocol::capture::*;
            let now = crate::Clock::now(self.clock.as_ref());
            Ok(DepthFrame {
                acquired_at: vinescan_protocol::time::Timestamp(now.as_nanos() - 50_000_000),
                intrinsics: Intrinsics::from_fov(4, 2, 60.0, 40.0),
                distortion: Distortion::None,
                depth: vec![0; 8],
                depth_unit_mm: 1.0,
                confidence: vec![0; 8],
                color: None,
                ir: None,
                depth_to_color: Extrinsics::IDENTITY,
            })
        }
    }

    #[tokio::test]
    async fn a_camera_handing_out_buffered_frames_does_not_conform() {
        let clock = std::sync::Arc::new(crate::SystemClock::new());
        let e = check_camera(
            &mut Buffered {
                clock: clock.clone(),
            },
            clock.as_ref(),
        )
        .await
        .unwrap_err();
        assert!(e.rule.contains("exposed after the call began"), "{e}");
    }
}
