//! The control plane's security with real Zenoh sessions on loopback: user/password over
//! TCP and mutual TLS with `vinescan certs`' certificates. Peers without credentials, with
//! a wrong password, in no role or viewers cannot start a scan or move the gantry (the
//! scan does not start, the sim gantry does not move); viewers still subscribe to
//! `/scan/status` and query the catalog; operators control. Also: e-stop latency from an
//! operator, malformed requests, the rate limit, and every unauthorised attempt counted.

#![allow(clippy::unwrap_used)]

use serde_json::Value;
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vinescan::engine::FaultPolicy;
use vinescan::rig::Rig;
use vinescan_drivers::GantryState;
use vinescan_protocol::config::{
    ControlAccess, ZenohAuth, ZenohConfig, ZenohMode, ZenohRoles, ZenohTls,
};
use vinescan_protocol::gantry_control::{GantryOp, GantryVerb};
use vinescan_protocol::proto::v1::ScanState;
use vinescan_protocol::topics::ControlVerb;
use vinescan_system_tests::{free_endpoint, sim_config, wait_state};

const OP_PASSWORD: &str = "op-pw-5f1e9c";
const VIEWER_PASSWORD: &str = "viewer-pw-77ad02";
const NOBODY_PASSWORD: &str = "nobody-pw-0b3c4d";

/// Unauthorised control attempts made and those that succeeded, over this module.
static ATTEMPTS: AtomicUsize = AtomicUsize::new(0);
static SUCCEEDED: AtomicUsize = AtomicUsize::new(0);

fn users_file(dir: &Path) -> std::path::PathBuf {
    let p = dir.join("users.txt");
    std::fs::write(
        &p,
        format!("op:{OP_PASSWORD}\nviewer:{VIEWER_PASSWORD}\nnobody:{NOBODY_PASSWORD}\n"),
    )
    .unwrap();
    p
}

fn roles() -> ZenohRoles {
    ZenohRoles {
        operators: vec!["op".into()],
        viewers: vec!["viewer".into()],
    }
}

/// A rig on `configs/sim.toml` with authorised control at `zenoh`'s endpoints.
async fn secured_rig(out: &Path, zenoh: impl FnOnce(&mut ZenohConfig)) -> Arc<Rig> {
    let mut loaded = sim_config(Some(free_endpoint()));
    loaded.config.sim.time_scale = 0.02;
    let z = &mut loaded.config.zenoh;
    z.control = ControlAccess::Authorised;
    z.roles = roles();
    zenoh(z);
    loaded.config.validate().unwrap();
    let rig = Rig::open(loaded, Some(out.to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap();
    let served = vinescan::control::serve(rig.clone()).unwrap();
    assert!(!served.is_empty(), "control is served");
    rig
}

fn endpoint(rig: &Rig) -> String {
    rig.loaded().config.zenoh.listen[0].clone()
}

/// A client session to `endpoint` with the user/password or TLS of `setup`; `Err` when
/// the daemon does not let it in.
pub(super) async fn client(
    endpoint: &str,
    setup: impl FnOnce(&mut ZenohConfig),
) -> Result<zenoh::Session, String> {
    let mut cfg = ZenohConfig {
        mode: ZenohMode::Client,
        listen: vec![],
        connect: vec![endpoint.to_owned()],
        ..Default::default()
    };
    setup(&mut cfg);
    tokio::time::timeout(
        Duration::from_secs(10),
        vinescan::live::open_session(&cfg, "sim"),
    )
    .await
    .map_err(|_| "timed out".to_string())?
    .map_err(|e| format!("{e:#}"))
}

pub(super) fn with_user(user: &str, password: &str) -> impl FnOnce(&mut ZenohConfig) {
    let (user, password) = (user.to_owned(), password.to_owned());
    move |c| {
        c.auth = ZenohAuth {
            user: Some(user),
            password: Some(password),
            ..Default::default()
        }
    }
}

/// Queries `key` with `body`; the first reply as JSON (`None`: no reply at all).
pub(super) async fn ask(session: &zenoh::Session, key: &str, body: &[u8]) -> Option<Value> {
    let replies = session
        .get(key)
        .payload(body.to_vec())
        .timeout(Duration::from_secs(2))
        .await
        .ok()?;
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result() {
            return serde_json::from_slice(&s.payload().to_bytes()).ok();
        }
    }
    None
}

pub(super) fn ok(v: &Option<Value>) -> bool {
    v.as_ref().is_some_and(|v| v["ok"] == true)
}

pub(super) const START_BODY: &[u8] =
    br#"{"width_mm": 100, "height_mm": 50, "recordings_per_point": 1, "depth_frames_per_point": 0}"#;

/// Tries every kind of control an unauthorised peer might: start, home, move, jog,
/// unlock, status. Counts attempts and successes; returns how many succeeded.
async fn try_to_control(session: &zenoh::Session, who: &str) -> usize {
    let attempts: [(String, &[u8]); 6] = [
        (ControlVerb::Start.key_expr("sim"), START_BODY),
        (GantryVerb::Home.key_expr("sim"), b""),
        (
            GantryVerb::Move.key_expr("sim"),
            br#"{"x_mm": 300, "y_mm": 200}"#,
        ),
        (
            GantryVerb::Jog.key_expr("sim"),
            br#"{"dx_mm": 10, "dy_mm": 0}"#,
        ),
        (GantryVerb::Unlock.key_expr("sim"), b""),
        (ControlVerb::Status.key_expr("sim"), b""),
    ];
    let mut succeeded = 0;
    for (key, body) in attempts {
        ATTEMPTS.fetch_add(1, Ordering::Relaxed);
        let reply = ask(session, &key, body).await;
        if reply.is_some() {
            // Any answer from a control key means the daemon served it.
            eprintln!("{who}: {key} answered {reply:?}");
            succeeded += 1;
            SUCCEEDED.fetch_add(1, Ordering::Relaxed);
        }
    }
    succeeded
}

async fn gantry_position(rig: &Rig) -> (f64, f64, GantryState) {
    let (_, s) = rig.gantry(GantryOp::Status).await.unwrap();
    (s.position.x_mm, s.position.y_mm, s.state)
}

fn report() {
    eprintln!(
        "unauthorised control attempts that succeeded: {} of {}",
        SUCCEEDED.load(Ordering::Relaxed),
        ATTEMPTS.load(Ordering::Relaxed)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn user_password_only_operators_control_and_viewers_watch() {
    let dir = tempfile::tempdir().unwrap();
    let users = users_file(dir.path());
    let rig = secured_rig(dir.path(), |z| z.auth.users_file = Some(users.clone())).await;
    let ep = endpoint(&rig);
    rig.gantry(GantryOp::Home).await.unwrap();
    let before = gantry_position(&rig).await;

    // Without credentials or with a wrong password: not let in, or let in to nothing.
    let mut unauthorised = 0;
    for (who, setup) in [
        ("no credentials", None),
        ("wrong password", Some(with_user("op", "not-the-password"))),
        (
            "a user in no role",
            Some(with_user("nobody", NOBODY_PASSWORD)),
        ),
        ("a viewer", Some(with_user("viewer", VIEWER_PASSWORD))),
    ] {
        let s = match setup {
            None => client(&ep, |_| {}).await,
            Some(f) => client(&ep, f).await,
        };
        match s {
            Ok(s) => {
                unauthorised += try_to_control(&s, who).await;
                s.close().await.unwrap();
            }
            Err(e) => {
                // Refused at the door: count the attempt, it did not succeed.
                ATTEMPTS.fetch_add(1, Ordering::Relaxed);
                eprintln!("{who}: session refused: {e}");
            }
        }
    }
    assert_eq!(unauthorised, 0);
    assert_eq!(rig.status().borrow().state, ScanState::Idle as i32);
    let after = gantry_position(&rig).await;
    assert_eq!(
        (before.0, before.1),
        (after.0, after.1),
        "the gantry did not move"
    );
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "no recording"
    );

    // A viewer subscribes to the status and queries the catalog.
    let viewer = client(&ep, with_user("viewer", VIEWER_PASSWORD))
        .await
        .unwrap();
    let statuses = viewer
        .declare_subscriber("vinescan/*/scan/status")
        .await
        .unwrap();
    let catalog = ask(&viewer, "vinescan/sim/catalog", b"").await;
    assert!(catalog.is_some(), "a viewer reads the catalog");
    tokio::time::sleep(Duration::from_millis(300)).await;

    // An operator moves the gantry and starts a scan; the viewer sees it run.
    let op = client(&ep, with_user("op", OP_PASSWORD)).await.unwrap();
    let moved = ask(
        &op,
        &GantryVerb::Move.key_expr("sim"),
        br#"{"x_mm": 120, "y_mm": 80}"#,
    )
    .await;
    assert!(ok(&moved), "{moved:?}");
    let (x, y, _) = gantry_position(&rig).await;
    assert!((x - 120.0).abs() < 0.1 && (y - 80.0).abs() < 0.1, "{x} {y}");
    let started = ask(&op, &ControlVerb::Start.key_expr("sim"), START_BODY).await;
    assert!(ok(&started), "{started:?}");
    let seen = tokio::time::timeout(Duration::from_secs(20), statuses.recv_async())
        .await
        .expect("the viewer sees a status")
        .unwrap();
    assert_eq!(seen.key_expr().as_str(), "vinescan/sim/scan/status");
    // A viewer still cannot abort the running scan.
    ATTEMPTS.fetch_add(1, Ordering::Relaxed);
    let abort = ask(&viewer, &ControlVerb::Abort.key_expr("sim"), b"").await;
    assert!(abort.is_none(), "{abort:?}");
    wait_state(&rig, ScanState::Finished, Duration::from_secs(60)).await;
    // A viewer may ask for the latest status (protobuf), as a subscriber that lost it
    // would; the live path may hand over the final one a moment after the rig's.
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let reply = viewer
            .get("vinescan/sim/scan/status")
            .timeout(Duration::from_secs(2))
            .await
            .unwrap()
            .recv_async()
            .await;
        let state = reply.ok().and_then(|r| {
            let bytes = r.result().ok()?.payload().to_bytes().to_vec();
            <vinescan_protocol::proto::v1::ScanStatus as prost::Message>::decode(&bytes[..])
                .ok()
                .map(|s| s.state)
        });
        if state == Some(ScanState::Finished as i32) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "a viewer's latest status says {state:?}, not finished"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    op.close().await.unwrap();
    viewer.close().await.unwrap();
    rig.close().await;
    report();
    assert_eq!(SUCCEEDED.load(Ordering::Relaxed), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn mutual_tls_certificates_decide_and_an_estop_arrives_in_under_100_ms() {
    let dir = tempfile::tempdir().unwrap();
    let certs = dir.path().join("certs");
    vinescan::certs_ops::generate(&vinescan::certs_ops::CertsArgs {
        out: certs.clone(),
        operator: vec!["op".into()],
        viewer: vec!["viewer".into()],
        host: vec![],
        days: 2,
    })
    .unwrap();
    let tls = |name: &str| ZenohTls {
        ca: certs.join("ca.pem"),
        cert: certs.join(format!("{name}.pem")),
        key: certs.join(format!("{name}-key.pem")),
        require_client_certs: true,
    };
    let out = dir.path().join("out");
    std::fs::create_dir(&out).unwrap();
    let tcp = free_endpoint();
    let tls_ep = tcp.replace("tcp/", "tls/");
    let daemon_tls = tls("daemon");
    let rig = secured_rig(&out, |z| {
        z.listen = vec![tls_ep.clone()];
        z.tls = Some(daemon_tls);
    })
    .await;
    rig.gantry(GantryOp::Home).await.unwrap();
    let before = gantry_position(&rig).await;

    // A viewer's certificate: in, but no control.
    let viewer = client(&tls_ep, |c| c.tls = Some(tls("viewer")))
        .await
        .unwrap();
    assert_eq!(try_to_control(&viewer, "a viewer (TLS)").await, 0);
    assert!(ask(&viewer, "vinescan/sim/catalog", b"").await.is_some());
    viewer.close().await.unwrap();
    // No client certificate: the handshake fails.
    let mut zc = zenoh::Config::default();
    for (k, v) in [
        ("mode", "\"client\"".to_string()),
        ("connect/endpoints", format!("[\"{tls_ep}\"]")),
        (
            "transport/link/tls/root_ca_certificate",
            format!("\"{}\"", certs.join("ca.pem").display()),
        ),
    ] {
        zc.insert_json5(k, &v).unwrap();
    }
    match tokio::time::timeout(Duration::from_secs(10), zenoh::open(zc)).await {
        Ok(Ok(s)) => {
            assert_eq!(try_to_control(&s, "no client certificate").await, 0);
            s.close().await.unwrap();
        }
        _ => {
            ATTEMPTS.fetch_add(1, Ordering::Relaxed);
        }
    }
    // Plain TCP to a TLS listener: nothing.
    ATTEMPTS.fetch_add(1, Ordering::Relaxed);
    assert!(client(&tcp, |_| {}).await.is_err());
    assert_eq!(gantry_position(&rig).await.0, before.0);
    assert_eq!(rig.status().borrow().state, ScanState::Idle as i32);

    // The operator: e-stop, timed from the query to the reply carrying the sim
    // gantry's state after the e-stop (an upper bound of the time to the gantry).
    let op = client(&tls_ep, |c| c.tls = Some(tls("op"))).await.unwrap();
    let mut ms = Vec::new();
    for _ in 0..20 {
        rig.gantry(GantryOp::Home).await.unwrap();
        let t0 = Instant::now();
        let reply = ask(&op, &GantryVerb::EStop.key_expr("sim"), b"").await;
        let dt = t0.elapsed();
        assert!(ok(&reply), "{reply:?}");
        assert_eq!(
            reply.as_ref().unwrap()["gantry"]["state"],
            "alarm",
            "{reply:?}"
        );
        assert!(matches!(
            gantry_position(&rig).await.2,
            GantryState::Alarm { .. }
        ));
        ms.push(dt.as_secs_f64() * 1e3);
    }
    ms.sort_by(f64::total_cmp);
    let (median, max) = (ms[ms.len() / 2], ms[ms.len() - 1]);
    eprintln!(
        "e-stop over mutual TLS, query to reply, 20 tries: median {median:.2} ms, max {max:.2} ms"
    );
    assert!(max < 100.0, "{ms:?}");
    op.close().await.unwrap();
    rig.close().await;
    report();
    assert_eq!(SUCCEEDED.load(Ordering::Relaxed), 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn malformed_requests_are_refused_and_a_flood_is_rate_limited() {
    let dir = tempfile::tempdir().unwrap();
    let users = users_file(dir.path());
    let rig = secured_rig(dir.path(), |z| {
        z.auth.users_file = Some(users.clone());
        z.control_rate_per_s = 1.0;
        z.control_burst = 5;
    })
    .await;
    let op = client(&endpoint(&rig), with_user("op", OP_PASSWORD))
        .await
        .unwrap();
    rig.gantry(GantryOp::Home).await.unwrap();
    let home = gantry_position(&rig).await;
    // Malformed: each a clear error, nothing changed. (Under the burst of 5 per verb.)
    for (key, body, says) in [
        (
            ControlVerb::Start.key_expr("sim"),
            &b"not json"[..],
            "start request",
        ),
        (
            ControlVerb::Start.key_expr("sim"),
            br#"{"width_mm": "wide"}"#,
            "width_mm",
        ),
        (
            ControlVerb::Start.key_expr("sim"),
            br#"{"recordings_per_point": 1000000000}"#,
            "recordings_per_point",
        ),
        (
            GantryVerb::Move.key_expr("sim"),
            br#"{"x_mm": 1e400}"#,
            "out of range",
        ),
        (
            GantryVerb::Move.key_expr("sim"),
            br#"{"x_mm": 5000, "y_mm": 0}"#,
            "soft limits",
        ),
        (
            GantryVerb::Jog.key_expr("sim"),
            br#"{"dx_mm": "left"}"#,
            "jog",
        ),
    ] {
        let r = ask(&op, &key, body).await.expect("an answer");
        assert_eq!(r["ok"], false, "{key}: {r}");
        let e = r["error"].as_str().unwrap();
        assert!(e.contains(says), "{key}: {e}");
    }
    assert_eq!(rig.status().borrow().state, ScanState::Idle as i32);
    let now = gantry_position(&rig).await;
    assert_eq!((now.0, now.1), (home.0, home.1));

    // A flood of 1 mm jogs: the first 5 and those the rate allows act, the rest are
    // refused with a JSON error and do not move the gantry.
    let (mut accepted, mut refused) = (0, 0);
    for _ in 0..30 {
        let r = ask(
            &op,
            &GantryVerb::Jog.key_expr("sim"),
            br#"{"dx_mm": 1, "dy_mm": 0}"#,
        )
        .await
        .expect("an answer");
        if r["ok"] == true {
            accepted += 1;
        } else {
            assert_eq!(r["rate_limited"], true, "{r}");
            assert!(
                r["error"].as_str().unwrap().contains("too many requests"),
                "{r}"
            );
            refused += 1;
        }
    }
    eprintln!("jog flood: {accepted} accepted, {refused} refused by the rate limit");
    assert!(refused >= 10, "{accepted} accepted, {refused} refused");
    let (x, _, _) = gantry_position(&rig).await;
    assert!(
        (x - (home.0 + accepted as f64)).abs() < 0.01,
        "moved by the accepted jogs only: {x} from {}, {accepted} accepted",
        home.0
    );
    // E-stop and hold are never limited.
    for _ in 0..15 {
        let r = ask(&op, &GantryVerb::Hold.key_expr("sim"), b"")
            .await
            .unwrap();
        assert!(r["rate_limited"].is_null(), "{r}");
    }
    for _ in 0..15 {
        let r = ask(&op, &GantryVerb::EStop.key_expr("sim"), b"")
            .await
            .unwrap();
        assert_eq!(r["ok"], true, "{r}");
    }
    op.close().await.unwrap();
    rig.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lab_defaults_refuse_control_and_serve_live_data() {
    let path = vinescan_system_tests::repo_root().join("configs/lab.toml");
    let lab = vinescan::config_file::load(&path).unwrap();
    assert_eq!(lab.config.zenoh.control, ControlAccess::Authorised);
    assert!(lab.config.zenoh.non_loopback_listen().is_empty());
    let why = vinescan::control::refusal(&lab.config.zenoh).expect("refused");
    assert!(why.contains("live data only"), "{why}");
    // The same keys on the simulated rig: no control queryables, live data still served.
    let out = tempfile::tempdir().unwrap();
    let mut loaded = sim_config(Some(free_endpoint()));
    loaded.config.zenoh.control = ControlAccess::Authorised;
    let rig = Rig::open(loaded, Some(out.path().to_owned()), FaultPolicy::Suspend)
        .await
        .unwrap();
    assert!(vinescan::control::serve(rig.clone()).unwrap().is_empty());
    let s = client(&endpoint(&rig), |_| {}).await.unwrap();
    assert_eq!(try_to_control(&s, "anyone (lab defaults)").await, 0);
    assert!(ask(&s, "vinescan/sim/catalog", b"").await.is_some());
    s.close().await.unwrap();
    rig.close().await;
    report();
    assert_eq!(SUCCEEDED.load(Ordering::Relaxed), 0);
}

/// The same rules seen by an independent client: Python's `eclipse-zenoh` with
/// user/password. A viewer reads the catalog but no control key answers it; without
/// credentials the session is refused or answered nothing; the operator moves the gantry.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_python_client_is_held_to_the_same_rules() {
    let dir = tempfile::tempdir().unwrap();
    let users = users_file(dir.path());
    let rig = secured_rig(dir.path(), |z| z.auth.users_file = Some(users.clone())).await;
    rig.gantry(GantryOp::Home).await.unwrap();
    let ep = endpoint(&rig);
    let py = |extra: Vec<String>| {
        let mut args = vec![ep.clone(), "sim".to_string()];
        args.extend(extra);
        tokio::task::spawn_blocking(move || {
            vinescan_system_tests::run_python(
                "zenoh_auth_client.py",
                &args,
                Duration::from_secs(60),
            )
        })
    };
    let s = |v: &[&str]| v.iter().map(|x| x.to_string()).collect::<Vec<_>>();
    for (who, extra) in [
        (
            "python viewer",
            s(&["--user", "viewer", "--password", VIEWER_PASSWORD]),
        ),
        ("python without credentials", vec![]),
        (
            "python wrong password",
            s(&["--user", "op", "--password", "wrong"]),
        ),
    ] {
        let (passed, json, log) = py(extra).await.unwrap();
        assert!(passed, "{who}: {log}");
        let tried = json["control_tried"].as_u64().unwrap_or(1) as usize;
        ATTEMPTS.fetch_add(tried.max(1), Ordering::Relaxed);
        let answered = json["control_answered"].as_u64().unwrap() as usize;
        SUCCEEDED.fetch_add(answered, Ordering::Relaxed);
        assert_eq!(answered, 0, "{who}: {log}");
        if who == "python viewer" {
            assert_eq!(json["catalog"], true, "{log}");
        }
    }
    let before = gantry_position(&rig).await;
    assert!(before.0.abs() < 0.1 && before.1.abs() < 0.1, "{before:?}");
    let (passed, json, log) = py(s(&[
        "--user",
        "op",
        "--password",
        OP_PASSWORD,
        "--expect-control",
    ]))
    .await
    .unwrap();
    assert!(passed, "{log}");
    assert_eq!(
        json["replies"]["vinescan/sim/control/gantry/move"]["ok"], true,
        "{log}"
    );
    let (x, y, _) = gantry_position(&rig).await;
    assert!(
        (x - 200.0).abs() < 0.1 && (y - 100.0).abs() < 0.1,
        "{x} {y}"
    );
    rig.close().await;
    report();
    assert_eq!(SUCCEEDED.load(Ordering::Relaxed), 0);
}

/// Two daemons with different rig names, each with its own operators: one peer
/// session connected to both sees both rigs' `/scan/status` through
/// `vinescan/*/scan/status`, and controls only the rig whose operator it is.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_rigs_one_client_controls_only_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let users = dir.path().join("users.txt");
    std::fs::write(
        &users,
        format!("alice:{OP_PASSWORD}\nbob:{VIEWER_PASSWORD}\n"),
    )
    .unwrap();
    let rig_on = |name: &'static str, operator: &'static str, viewer: &'static str| {
        let users = users.clone();
        let out = dir.path().join(name);
        std::fs::create_dir(&out).unwrap();
        async move {
            let mut loaded = sim_config(Some(free_endpoint()));
            loaded.config.rig.name = name.into();
            loaded.config.sim.time_scale = 0.02;
            let z = &mut loaded.config.zenoh;
            z.control = ControlAccess::Authorised;
            z.auth.users_file = Some(users);
            z.roles = ZenohRoles {
                operators: vec![operator.into()],
                viewers: vec![viewer.into()],
            };
            let rig = Rig::open(loaded, Some(out), FaultPolicy::Suspend)
                .await
                .unwrap();
            assert!(!vinescan::control::serve(rig.clone()).unwrap().is_empty());
            rig
        }
    };
    let a = rig_on("rig-a", "alice", "bob").await;
    let b = rig_on("rig-b", "bob", "alice").await;
    // A peer (a client session connects to one endpoint only), listening nowhere.
    let mut cfg = ZenohConfig {
        mode: ZenohMode::Peer,
        listen: vec![],
        connect: vec![endpoint(&a), endpoint(&b)],
        ..Default::default()
    };
    with_user("alice", OP_PASSWORD)(&mut cfg);
    let alice = vinescan::live::open_session(&cfg, "rig-a").await.unwrap();
    let statuses = alice
        .declare_subscriber("vinescan/*/scan/status")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Alice is an operator of rig-a only.
    let started = ask(&alice, &ControlVerb::Start.key_expr("rig-a"), START_BODY).await;
    assert!(ok(&started), "{started:?}");
    ATTEMPTS.fetch_add(1, Ordering::Relaxed);
    let refused = ask(&alice, &ControlVerb::Start.key_expr("rig-b"), START_BODY).await;
    if refused.is_some() {
        SUCCEEDED.fetch_add(1, Ordering::Relaxed);
    }
    assert!(refused.is_none(), "{refused:?}");
    assert_eq!(b.status().borrow().state, ScanState::Idle as i32);
    // Bob, rig-b's operator, starts rig-b; alice sees both rigs' status.
    let mut cfg_b = cfg.clone();
    with_user("bob", VIEWER_PASSWORD)(&mut cfg_b);
    let bob = vinescan::live::open_session(&cfg_b, "rig-b").await.unwrap();
    let started = ask(&bob, &ControlVerb::Start.key_expr("rig-b"), START_BODY).await;
    assert!(ok(&started), "{started:?}");
    let mut seen = std::collections::BTreeSet::new();
    let deadline = Instant::now() + Duration::from_secs(30);
    while seen.len() < 2 && Instant::now() < deadline {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_secs(1), statuses.recv_async()).await
        {
            seen.insert(s.key_expr().as_str().to_owned());
        }
    }
    assert_eq!(
        seen.into_iter().collect::<Vec<_>>(),
        ["vinescan/rig-a/scan/status", "vinescan/rig-b/scan/status"]
    );
    wait_state(&a, ScanState::Finished, Duration::from_secs(60)).await;
    wait_state(&b, ScanState::Finished, Duration::from_secs(60)).await;
    alice.close().await.unwrap();
    bob.close().await.unwrap();
    a.close().await;
    b.close().await;
    assert_eq!(SUCCEEDED.load(Ordering::Relaxed), 0);
}

/// E-stop while the gantry moves, through the real GRBL driver on a pseudo-terminal
/// against the GRBL emulator (`configs/emulated.toml`, real-time motion at 50 mm/s),
/// from an operator logged in with user/password: the stop reaches the controller in
/// under 100 ms, the reply says alarm, and the gantry stays where it stopped, short of
/// the target.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_estop_mid_move_stops_the_real_grbl_driver_in_under_100_ms() {
    let dir = tempfile::tempdir().unwrap();
    let mut loaded = vinescan_system_tests::emulated_config(&dir.path().join("grbl"));
    // The test runs the GRBL emulator itself, to see when the stop reaches it, with its
    // motion at 10× real time (the file's 0 completes every move at once).
    let mut table = loaded.config.emulators.remove("grbl").unwrap();
    table.insert("time_scale".into(), 0.1.into());
    let emulator_cfg: vinescan_simulator::grbl::GrblEmulatorConfig =
        serde_json::from_value(Value::Object(table.into_iter().collect())).unwrap();
    let emulator = vinescan_simulator::grbl::GrblEmulator::standalone(&emulator_cfg).unwrap();
    // To the rig the gantry is now a real device: it runs on real time.
    loaded.config.sim.time_scale = 1.0;
    let z = &mut loaded.config.zenoh;
    z.enabled = true;
    z.listen = vec![free_endpoint()];
    z.control = ControlAccess::Authorised;
    z.auth.users_file = Some(users_file(dir.path()));
    z.roles = roles();
    loaded.config.validate().unwrap();
    let ep = loaded.config.zenoh.listen[0].clone();
    let rig = Rig::open(loaded, Some(dir.path().join("out")), FaultPolicy::Suspend)
        .await
        .unwrap();
    assert!(!vinescan::control::serve(rig.clone()).unwrap().is_empty());
    let op = Arc::new(client(&ep, with_user("op", OP_PASSWORD)).await.unwrap());
    rig.gantry(GantryOp::Home).await.unwrap();
    let (x0, y0, _) = gantry_position(&rig).await;
    assert!(x0 > 1300.0, "homed to the +X+Y corner: {x0}");
    // 1300 mm at 50 mm/s: 26 s of emulated motion, 2.6 s here; the move's reply waits
    // for its end.
    let mover = op.clone();
    let moving = tokio::spawn(async move {
        let target = format!(r#"{{"x_mm": 100, "y_mm": {y0}}}"#);
        let started = Instant::now();
        let r = mover
            .get(GantryVerb::Move.key_expr("sim"))
            .payload(target.into_bytes())
            .timeout(Duration::from_secs(60))
            .await
            .unwrap()
            .recv_async()
            .await;
        (r.is_ok(), started.elapsed())
    });
    // The gantry's status waits behind the move; the e-stop does not (its own handle).
    tokio::time::sleep(Duration::from_millis(800)).await;
    let t0 = Instant::now();
    let reply = ask(&op, &GantryVerb::EStop.key_expr("sim"), b"").await;
    let dt = t0.elapsed();
    assert!(ok(&reply), "{reply:?}");
    let reached = emulator
        .last_stop_byte_at()
        .expect("the stop reached the controller")
        .duration_since(t0);
    assert_eq!(
        reply.as_ref().unwrap()["gantry"]["state"],
        "alarm",
        "{reply:?}"
    );
    let (answered, took) = moving.await.unwrap();
    let (x1, y1, s1) = gantry_position(&rig).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let (x2, y2, s2) = gantry_position(&rig).await;
    eprintln!(
        "e-stop mid-move (GRBL emulator, real driver): at the controller after {:.2} ms, \
         the reply (reset confirmed) after {:.2} ms; stopped at x {x1:.1} mm on the way \
         from {x0:.1} to 100 mm",
        reached.as_secs_f64() * 1e3,
        dt.as_secs_f64() * 1e3
    );
    assert!(
        took < Duration::from_millis(2000),
        "the move's query ended with the stop, before the move would have: {answered} {took:?}"
    );
    assert!(
        matches!(s1, GantryState::Alarm { .. }) && matches!(s2, GantryState::Alarm { .. }),
        "{s1:?} {s2:?}"
    );
    assert!(
        (x2 - x1).abs() < 0.01 && (y2 - y1).abs() < 0.01,
        "still moving: {x1} → {x2}"
    );
    assert!(
        x1 > 150.0 && x1 < x0 - 20.0 && (y1 - y0).abs() < 0.01,
        "stopped short: ({x1}, {y1}) from ({x0}, {y0})"
    );
    assert!(reached < Duration::from_millis(100), "{reached:?}");
    Arc::try_unwrap(op).ok().unwrap().close().await.unwrap();
    rig.close().await;
    emulator.stop();
}
