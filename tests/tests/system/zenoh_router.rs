//! Two rigs behind a real `zenohd` router (1.10.2, `cargo install zenohd --version 1.10.2
//! --locked`; `.ci/run` installs it; `VINESCAN_ZENOHD` names another binary), with the
//! router's access control written by `vinescan::router_config` from the rigs' configs.
//! Each daemon is a client of the router with `zenoh.control = "router"`; the clients
//! are clients of the router too and never reach a daemon directly. Shows: a subscriber
//! to `vinescan/*/scan/status` sees both rigs (those it has a role on); each operator
//! controls only its own rig, even the one it watches;
//! a viewer watches both and controls neither; a known user with no role and an unknown
//! one get nothing; e-stop through the router.

#![allow(clippy::unwrap_used)]

use super::control_security::{ask, client, ok, with_user, START_BODY};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};
use vinescan::engine::FaultPolicy;
use vinescan::rig::Rig;
use vinescan::router_config::{router_config, RigAccess};
use vinescan_protocol::config::{ControlAccess, ZenohAuth, ZenohMode, ZenohRoles};
use vinescan_protocol::gantry_control::{GantryOp, GantryVerb};
use vinescan_protocol::proto::v1::ScanState;
use vinescan_protocol::topics::ControlVerb;
use vinescan_system_tests::{free_endpoint, sim_config, wait_state};

/// `(user, password)` of every login: the two daemons, an operator per rig, a viewer of
/// both, and a user the router knows who has no role.
const USERS: [(&str, &str); 6] = [
    ("rig-a", "rig-a-pw-1d9e"),
    ("rig-b", "rig-b-pw-4c2a"),
    ("alice", "alice-pw-83b1"),
    ("bob", "bob-pw-5e07"),
    ("carol", "carol-pw-c6f3"),
    ("mallory", "mallory-pw-0aa4"),
];

fn password(user: &str) -> &'static str {
    USERS.iter().find(|(u, _)| *u == user).unwrap().1
}

/// The `zenohd` binary: `VINESCAN_ZENOHD`, else `zenohd` on `PATH`.
fn zenohd() -> PathBuf {
    if let Some(p) = std::env::var_os("VINESCAN_ZENOHD") {
        return PathBuf::from(p);
    }
    std::env::var_os("PATH")
        .into_iter()
        .flat_map(|p| std::env::split_paths(&p).collect::<Vec<_>>())
        .map(|d| d.join("zenohd"))
        .find(|p| p.is_file())
        .expect(
            "this test needs zenohd 1.10.2: `cargo install zenohd --version 1.10.2 --locked` \
             (.ci/run installs it), or VINESCAN_ZENOHD=/path/to/zenohd",
        )
}

/// A running `zenohd`, killed when dropped.
struct Router {
    child: Child,
    log: PathBuf,
}

impl Drop for Router {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Router {
    /// Starts `zenohd -c config` and waits until it accepts connections on `port`.
    fn start(config: &Path, port: u16, log: PathBuf) -> Self {
        let out = std::fs::File::create(&log).unwrap();
        let child = Command::new(zenohd())
            .arg("-c")
            .arg(config)
            .env("RUST_LOG", "warn")
            .stdout(out.try_clone().unwrap())
            .stderr(out)
            .stdin(Stdio::null())
            .spawn()
            .expect("starting zenohd");
        let mut router = Router { child, log };
        let deadline = Instant::now() + Duration::from_secs(30);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            if let Ok(Some(status)) = router.child.try_wait() {
                panic!("zenohd exited ({status}): {}", router.log_text());
            }
            assert!(
                Instant::now() < deadline,
                "zenohd did not listen within 30 s"
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        router
    }

    fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

/// A rig named `name` on `configs/sim.toml`, a client of the router at `router`, its
/// control decided by the router; `operator` and `viewers` are its roles.
fn rig_config(
    name: &str,
    router: &str,
    operator: &str,
    viewers: &[&str],
) -> vinescan::config_file::LoadedConfig {
    let mut loaded = sim_config(Some(free_endpoint()));
    loaded.config.rig.name = name.into();
    loaded.config.sim.time_scale = 0.02;
    let z = &mut loaded.config.zenoh;
    z.mode = ZenohMode::Client;
    z.listen = vec![];
    z.connect = vec![router.to_owned()];
    z.control = ControlAccess::Router;
    z.auth = ZenohAuth {
        user: Some(name.into()),
        password: Some(password(name).into()),
        ..Default::default()
    };
    z.roles = ZenohRoles {
        operators: vec![operator.into()],
        viewers: viewers.iter().map(|v| v.to_string()).collect(),
    };
    loaded.config.validate().unwrap();
    loaded
}

async fn open_rig(loaded: vinescan::config_file::LoadedConfig, out: PathBuf) -> Arc<Rig> {
    std::fs::create_dir_all(&out).unwrap();
    let rig = Rig::open(loaded, Some(out), FaultPolicy::Suspend)
        .await
        .unwrap();
    assert!(
        !vinescan::control::serve(rig.clone()).unwrap().is_empty(),
        "control is served behind the router"
    );
    rig
}

/// Every control verb a stray client might try on `rig`; how many were answered.
async fn control_answered(session: &zenoh::Session, rig: &str, who: &str) -> (usize, usize) {
    let attempts: [(String, &[u8]); 6] = [
        (ControlVerb::Start.key_expr(rig), START_BODY),
        (ControlVerb::Abort.key_expr(rig), b""),
        (ControlVerb::Status.key_expr(rig), b""),
        (GantryVerb::Home.key_expr(rig), b""),
        (
            GantryVerb::Move.key_expr(rig),
            br#"{"x_mm": 300, "y_mm": 200}"#,
        ),
        (
            GantryVerb::Jog.key_expr(rig),
            br#"{"dx_mm": 10, "dy_mm": 0}"#,
        ),
    ];
    let tried = attempts.len();
    let mut answered = 0;
    for (key, body) in attempts {
        if let Some(reply) = ask(session, &key, body).await {
            eprintln!("{who}: {key} answered {reply}");
            answered += 1;
        }
    }
    (answered, tried)
}

/// The rigs' scan statuses `sub` receives within `limit`, by key.
async fn rigs_seen(
    sub: &zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
    limit: Duration,
) -> std::collections::BTreeSet<String> {
    let mut seen = std::collections::BTreeSet::new();
    let deadline = Instant::now() + limit;
    while seen.len() < 2 && Instant::now() < deadline {
        if let Ok(Ok(s)) = tokio::time::timeout(Duration::from_millis(500), sub.recv_async()).await
        {
            seen.insert(s.key_expr().as_str().to_owned());
        }
    }
    seen
}

/// A `zenohd` router with the config `vinescan::router_config` writes for rig-a and
/// rig-b (`with_rules = false`: its access control switched off), and the two rigs
/// behind it. Alice operates rig-a and watches rig-b; bob operates rig-b; carol watches
/// both; mallory has no role.
async fn two_rigs_behind_a_router(
    dir: &Path,
    with_rules: bool,
) -> (Router, String, Arc<Rig>, Arc<Rig>) {
    let users_file = dir.join("users.txt");
    let users: String = USERS.iter().map(|(u, p)| format!("{u}:{p}\n")).collect();
    std::fs::write(&users_file, users).unwrap();
    let router_ep = free_endpoint();
    let port: u16 = router_ep.rsplit(':').next().unwrap().parse().unwrap();
    let a_cfg = rig_config("rig-a", &router_ep, "alice", &["carol"]);
    let b_cfg = rig_config("rig-b", &router_ep, "bob", &["carol", "alice"]);
    let rigs = [
        RigAccess::of(&a_cfg.config, "rig-a").unwrap(),
        RigAccess::of(&b_cfg.config, "rig-b").unwrap(),
    ];
    let router_file = dir.join("router.json5");
    let mut cfg = router_config(&rigs, std::slice::from_ref(&router_ep), &users_file);
    if !with_rules {
        cfg["access_control"]["enabled"] = false.into();
    }
    std::fs::write(&router_file, serde_json::to_string_pretty(&cfg).unwrap()).unwrap();
    let router = Router::start(&router_file, port, dir.join("zenohd.log"));
    let a = open_rig(a_cfg, dir.join("a")).await;
    let b = open_rig(b_cfg, dir.join("b")).await;
    (router, router_ep, a, b)
}

/// The negative control: the same router, rigs and requests with the router's access
/// control off. The daemons serve control (`"router"` trusts the router), so the
/// requests the rules refuse are answered: the refusals come from the rules.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_the_routers_rules_the_same_requests_are_answered() {
    let dir = tempfile::tempdir().unwrap();
    let (router, router_ep, a, b) = two_rigs_behind_a_router(dir.path(), false).await;
    let mallory = client(&router_ep, with_user("mallory", password("mallory")))
        .await
        .unwrap();
    let status = ask(&mallory, &ControlVerb::Status.key_expr("rig-a"), b"").await;
    assert!(ok(&status), "{status:?} {}", router.log_text());
    let status = ask(&mallory, &ControlVerb::Status.key_expr("rig-b"), b"").await;
    assert!(ok(&status), "{status:?}");
    mallory.close().await.unwrap();
    a.close().await;
    b.close().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_rigs_through_a_zenohd_router_each_operator_controls_only_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let (router, router_ep, a, b) = two_rigs_behind_a_router(dir.path(), true).await;
    let login = |user: &'static str| client(&router_ep, with_user(user, password(user)));
    let alice = login("alice").await.unwrap();
    let bob = login("bob").await.unwrap();
    let carol = login("carol").await.unwrap();
    let mallory = login("mallory").await.unwrap();
    let alice_sees = alice
        .declare_subscriber("vinescan/*/scan/status")
        .await
        .unwrap();
    let carol_sees = carol
        .declare_subscriber("vinescan/*/scan/status")
        .await
        .unwrap();
    let mallory_sees = mallory
        .declare_subscriber("vinescan/*/scan/status")
        .await
        .unwrap();
    tokio::time::sleep(Duration::from_millis(500)).await;

    // Unauthorised: alice on rig-b, bob on rig-a, carol and mallory on both.
    let mut tried = 0;
    let mut succeeded = 0;
    for (session, rig, who) in [
        (&alice, "rig-b", "alice"),
        (&bob, "rig-a", "bob"),
        (&carol, "rig-a", "carol"),
        (&carol, "rig-b", "carol"),
        (&mallory, "rig-a", "mallory"),
        (&mallory, "rig-b", "mallory"),
    ] {
        let (answered, n) = control_answered(session, rig, who).await;
        succeeded += answered;
        tried += n;
    }
    // A user the router does not know is not let in at all.
    tried += 1;
    let stranger = client(&router_ep, with_user("eve", "guessed-pw")).await;
    if let Ok(s) = &stranger {
        let (answered, n) = control_answered(s, "rig-a", "eve").await;
        succeeded += answered;
        tried += n;
    }
    eprintln!(
        "through the router: unauthorised control attempts that succeeded: {succeeded} of {tried}"
    );
    assert_eq!(succeeded, 0, "{}", router.log_text());
    assert_eq!(a.status().borrow().state, ScanState::Idle as i32);
    assert_eq!(b.status().borrow().state, ScanState::Idle as i32);

    // Authorised: each operator starts its own rig.
    let started = ask(&alice, &ControlVerb::Start.key_expr("rig-a"), START_BODY).await;
    assert!(ok(&started), "{started:?} {}", router.log_text());
    let started = ask(&bob, &ControlVerb::Start.key_expr("rig-b"), START_BODY).await;
    assert!(ok(&started), "{started:?}");
    let both = ["vinescan/rig-a/scan/status", "vinescan/rig-b/scan/status"];
    let seen = rigs_seen(&alice_sees, Duration::from_secs(30)).await;
    assert_eq!(seen.into_iter().collect::<Vec<_>>(), both, "alice");
    let seen = rigs_seen(&carol_sees, Duration::from_secs(30)).await;
    assert_eq!(
        seen.into_iter().collect::<Vec<_>>(),
        both,
        "carol, a viewer"
    );
    // A viewer queries the schemas' catalog and the latest status; the role-less user
    // gets no live data.
    assert!(ask(&carol, "vinescan/rig-b/catalog", b"").await.is_some());
    assert!(ask(&mallory, "vinescan/rig-b/catalog", b"").await.is_none());
    wait_state(&a, ScanState::Finished, Duration::from_secs(60)).await;
    wait_state(&b, ScanState::Finished, Duration::from_secs(60)).await;
    assert!(
        mallory_sees.try_recv().unwrap().is_none(),
        "a user with no role received live data"
    );

    // E-stop through the router, from the operator (the gantry idle, homed first).
    let mut ms = Vec::new();
    for _ in 0..10 {
        // The scan's status says finished a moment before the rig lets the gantry go.
        let deadline = Instant::now() + Duration::from_secs(10);
        while let Err(e) = a.gantry(GantryOp::Home).await {
            assert!(Instant::now() < deadline, "{e}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let t = Instant::now();
        let r = ask(&alice, &GantryVerb::EStop.key_expr("rig-a"), b"").await;
        ms.push(t.elapsed().as_secs_f64() * 1e3);
        assert!(ok(&r), "{r:?}");
        assert_eq!(r.as_ref().unwrap()["gantry"]["state"], "alarm", "{r:?}");
    }
    ms.sort_by(f64::total_cmp);
    eprintln!(
        "e-stop through the router: median {:.2} ms, max {:.2} ms",
        ms[ms.len() / 2],
        ms[ms.len() - 1]
    );
    assert!(ms[ms.len() - 1] < 100.0, "{ms:?}");
    for s in [alice, bob, carol, mallory] {
        s.close().await.unwrap();
    }
    a.close().await;
    b.close().await;
    drop(router);
}
