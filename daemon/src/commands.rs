//! What each subcommand does.

use crate::cli::{
    summary_json, CliError, CtlArgs, CtlVerb, DaemonArgs, GantryArgs, OnFault, PlanArgs, ScanArgs,
    ScanRequest, Signal, SimEmulator,
};
use crate::engine::FaultPolicy;
use crate::live::zerr;
use crate::rig::Rig;
use anyhow::Context;
use std::io::IsTerminal;
use std::process::ExitCode;
use std::time::Duration;
use vinescan_protocol::config::ZenohMode;
use vinescan_protocol::proto::v1::ScanState;
use vinescan_protocol::topics::ControlVerb;

/// `vinescan scan`: exit 0 when every point was recorded, 130 when interrupted by
/// Ctrl-C (143 by SIGTERM), 1 when the scan failed or was aborted, 2 for bad input.
pub async fn scan(args: ScanArgs) -> Result<ExitCode, CliError> {
    let loaded = crate::cli::load_config(&args.config)?;
    let req = ScanRequest {
        loaded,
        overrides: args.plan.overrides(),
        out: args.out.clone(),
        fault_policy: match args.on_fault {
            OnFault::Suspend => FaultPolicy::Suspend,
            OnFault::Abort => FaultPolicy::Abort,
        },
        progress: true,
    };
    let stopped_by: std::sync::Arc<std::sync::Mutex<Option<Signal>>> = Default::default();
    let flag = stopped_by.clone();
    let json = args.json;
    let status: crate::cli::ScanWatch = Default::default();
    let status_slot = status.clone();
    let outcome = crate::cli::run_scan_resuming(req, args.resume.as_deref(), status_slot, async move {
        let signal = crate::cli::shutdown_signal().await;
        if let Ok(mut f) = flag.lock() {
            *f = Some(signal);
        }
        eprintln!(
            "vinescan: {}; closing the recording (Ctrl-C again to quit at once, leaving the .part file)",
            signal.reason()
        );
        tokio::spawn(async move {
            let again = crate::cli::shutdown_signal().await;
            // Quit at once, but still say what is on disk so far.
            let snapshot = status.lock().ok().and_then(|s| s.clone());
            if let Some((part, rx)) = snapshot {
                let st = rx.borrow().clone();
                let summary = crate::status_json::ScanSummaryJson {
                    mcap: part,
                    points: u64::from(st.points_done),
                    recordings: st.recordings_done,
                    depth_frames: st.depth_frames_done,
                    duration_s: 0.0,
                    live_dropped: st.live_dropped,
                    points_flagged: u64::from(st.points_flagged),
                    recordings_recaptured: u64::from(st.recordings_recaptured),
                    // Quitting at once: the live processing's volumes are not final.
                    volumes_ml: None,
                    processing: None,
                    berries: None,
                };
                if json {
                    if let Ok(text) = serde_json::to_string(&summary) {
                        println!("{text}");
                    }
                }
                eprintln!(
                    "vinescan: {} again; quitting at once: {} is left partial ({} points, {} recordings)",
                    again.reason(),
                    summary.mcap.display(),
                    summary.points,
                    summary.recordings
                );
            }
            std::process::exit(exit_code_for(again).into());
        });
        signal.reason().to_owned()
    })
    .await?;
    let summary = summary_json(&outcome);
    if args.json {
        println!(
            "{}",
            serde_json::to_string(&summary).map_err(anyhow::Error::from)?
        );
    }
    let mb = outcome.bytes as f64 / 1e6;
    eprintln!(
        "vinescan: {} — {} ({mb:.1} MB, {} recordings, {} depth frames, {:.1} s, {} live messages dropped)",
        outcome.report.message,
        outcome.mcap.display(),
        summary.recordings,
        summary.depth_frames,
        summary.duration_s,
        summary.live_dropped
    );
    let signal = stopped_by.lock().ok().and_then(|s| *s);
    if outcome.finished() {
        Ok(ExitCode::SUCCESS)
    } else if let (Some(sig), ScanState::Aborted) = (signal, outcome.report.state) {
        Ok(ExitCode::from(exit_code_for(sig)))
    } else {
        Ok(ExitCode::FAILURE)
    }
}

/// 128 + the signal number, as shells report it.
fn exit_code_for(signal: Signal) -> u8 {
    match signal {
        Signal::Interrupt => 130,
        Signal::Terminate => 143,
    }
}

/// `vinescan bench`: the scan, then throughput and peak memory on stderr (and the usual
/// JSON with `--json`).
pub async fn bench(mut args: ScanArgs) -> Result<ExitCode, CliError> {
    let json = args.json;
    args.json = false;
    if args.resume.is_some() {
        return Err(CliError::Input(
            "bench runs a whole new scan; --resume is for `vinescan scan`".into(),
        ));
    }
    let loaded = crate::cli::load_config(&args.config)?;
    let req = ScanRequest {
        loaded,
        overrides: args.plan.overrides(),
        out: args.out.clone(),
        fault_policy: FaultPolicy::Abort,
        progress: false,
    };
    let outcome = crate::cli::run_scan(req, async {
        crate::cli::shutdown_signal().await.reason().to_owned()
    })
    .await?;
    let s = summary_json(&outcome);
    let mb = outcome.bytes as f64 / 1e6;
    let rss = crate::health::peak_rss_mib().map_or("unknown".into(), |m| format!("{m:.0} MiB"));
    eprintln!(
        "bench: {} points, {} recordings, {} depth frames in {:.2} s; MCAP {mb:.1} MB at {:.1} MB/s; {:.0} recordings/s; peak RSS {rss}; live dropped {}",
        s.points,
        s.recordings,
        s.depth_frames,
        s.duration_s,
        mb / s.duration_s.max(1e-9),
        s.recordings as f64 / s.duration_s.max(1e-9),
        s.live_dropped
    );
    if json {
        println!(
            "{}",
            serde_json::to_string(&s).map_err(anyhow::Error::from)?
        );
    }
    Ok(if outcome.finished() {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}

/// `vinescan daemon`.
pub async fn daemon(args: DaemonArgs) -> Result<ExitCode, CliError> {
    let loaded = crate::cli::load_config(&args.config)?;
    let path = loaded.path.clone();
    if !loaded.config.zenoh.enabled {
        return Err(CliError::Input(format!(
            "{}: zenoh.enabled is false, but the daemon is steered over Zenoh",
            path.display()
        )));
    }
    crate::cli::check_listen_ports(&loaded.config.zenoh.listen)?;
    let rig_name = loaded.config.rig.name.clone();
    let open = loaded.config.zenoh.non_loopback_listen().join(", ");
    let rig = Rig::open(loaded, args.out.clone(), FaultPolicy::Suspend).await?;
    crate::control::serve(rig.clone())?;
    let listen = rig.loaded().config.zenoh.listen.clone();
    let control = if crate::control::refusal(&rig.loaded().config.zenoh).is_none() {
        format!("control on vinescan/{rig_name}/control/*")
    } else {
        "no control (see above)".into()
    };
    eprintln!("vinescan daemon: rig `{rig_name}` listening on {listen:?}; {control}");
    if let Some(addr) = rig.foxglove_addr() {
        eprintln!("vinescan daemon: Foxglove live view on ws://{addr}");
    }
    if !open.is_empty() && crate::control::refusal(&rig.loaded().config.zenoh).is_none() {
        eprintln!(
            "vinescan daemon: listening beyond this machine ({open}); only authenticated peers connect"
        );
    }
    let signal = crate::cli::shutdown_signal().await;
    eprintln!(
        "vinescan daemon: {}; shutting down (closing any recording first)",
        signal.reason()
    );
    // Abort the running scan, if any, and wait until its file is closed and renamed.
    let reason = format!("daemon shutting down: {}", signal.reason());
    tokio::select! {
        () = rig.shutdown(&reason) => {}
        again = crate::cli::shutdown_signal() => {
            eprintln!("vinescan daemon: {} again; quitting at once", again.reason());
            return Ok(ExitCode::from(exit_code_for(again)));
        }
    }
    rig.close().await;
    Ok(ExitCode::SUCCESS)
}

/// `vinescan plan`.
pub fn plan(args: PlanArgs) -> Result<ExitCode, CliError> {
    let loaded = crate::config_file::load(&args.config).map_err(CliError::Config)?;
    let plan = loaded
        .plan_with(&args.plan.overrides())
        .map_err(CliError::Config)?;
    println!(
        "{} × {} = {} points per phase, phases {:?}, {} recordings and {} depth frames per point, {} recordings in all",
        plan.nx,
        plan.ny,
        plan.points_per_phase(),
        plan.phases.iter().map(|p| &p.name).collect::<Vec<_>>(),
        plan.recordings_per_point,
        plan.depth_frames_per_point,
        plan.total_recordings()
    );
    let pre = vinescan_protocol::preflight::Preflight::estimate(&loaded.config, &plan);
    let mins = pre.rig_time.as_secs_f64() / 60.0;
    println!(
        "at least {mins:.1} min of rig time; the recording takes at most {:.2} GB",
        pre.max_bytes as f64 / 1e9
    );
    if args.points {
        for p in plan.points() {
            println!(
                "{}\t{}\t{}\t{:.3}\t{:.3}",
                p.index, p.grid_x, p.grid_y, p.position.x_mm, p.position.y_mm
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `vinescan gantry`: opens only the gantry, carries out one command and prints the
/// controller's state and position. Exit 0 when it worked, 2 for bad input (a target
/// outside the limits is refused before anything is sent), 1 when the gantry failed.
pub async fn gantry(args: GantryArgs) -> Result<ExitCode, CliError> {
    let op = args.command.op()?;
    let loaded = crate::cli::load_with_time_scale(&args.config, args.time_scale)?;
    let cfg = &loaded.config;
    let mut devices = crate::devices::Devices::build(cfg)?;
    devices
        .reopen(crate::devices::Role::Gantry)
        .await
        .map_err(|e| CliError::Other(anyhow::anyhow!("{e}")))?;
    let feed = cfg.devices.gantry.feed_rate_mm_min;
    let done = crate::gantry_ops::perform(&mut devices.gantry, op, feed).await;
    let status = devices.gantry.status().await;
    let ok = done.is_ok();
    let refused_input = matches!(
        &done,
        Err(e) if matches!(e.kind, vinescan_drivers::ErrorKind::LimitViolation | vinescan_drivers::ErrorKind::InvalidArgument)
    );
    if args.json {
        let mut v = serde_json::json!({"ok": ok});
        match &done {
            Ok(m) if !m.is_empty() => v["message"] = m.clone().into(),
            Ok(_) => {}
            Err(e) => v["error"] = e.to_string().into(),
        }
        match &status {
            Ok(s) => v["gantry"] = crate::gantry_ops::status_json(s),
            Err(e) => v["status_error"] = e.to_string().into(),
        }
        println!("{v}");
    } else {
        match &done {
            Ok(m) if !m.is_empty() => println!("{m}"),
            Ok(_) => {}
            Err(e) => eprintln!("error: {e}"),
        }
        match &status {
            Ok(s) => println!("{}", crate::gantry_ops::status_line(s)),
            Err(e) => eprintln!("error: reading the status afterwards: {e}"),
        }
    }
    Ok(match (ok, refused_input) {
        (true, _) => ExitCode::SUCCESS,
        (false, true) => ExitCode::from(2),
        (false, false) => ExitCode::FAILURE,
    })
}

/// `vinescan sim <emulator>`: serves the emulator until SIGINT/SIGTERM (exit 0), then
/// removes its symlink.
pub async fn sim(emulator: SimEmulator) -> Result<ExitCode, CliError> {
    let SimEmulator::Grbl(args) = emulator;
    let mut cfg = match &args.config {
        Some(path) => {
            let loaded = crate::config_file::load(path).map_err(CliError::Config)?;
            crate::drivers::Emulators::from_config(&loaded.config)
                .map_err(|e| {
                    CliError::Config(crate::config_file::ConfigFileError::from_validation(
                        path, e,
                    ))
                })?
                .grbl
                .ok_or_else(|| {
                    CliError::Input(format!("{}: has no [emulators.grbl] table", path.display()))
                })?
        }
        None => vinescan_simulator::GrblEmulatorConfig::new(&args.pty),
    };
    cfg.pty = args.pty.clone();
    if let Some(t) = args.time_scale {
        cfg.time_scale = Some(t);
    }
    for (i, f) in args.fault.iter().enumerate() {
        #[derive(serde::Deserialize)]
        struct One {
            f: vinescan_simulator::EmulatorFault<vinescan_simulator::GrblFault>,
        }
        let one: One = toml::from_str(&format!("f = {{ {f} }}"))
            .map_err(|e| CliError::Input(format!("--fault {}: {}", i + 1, e.message().trim())))?;
        cfg.faults.push(one.f);
    }
    cfg.validate().map_err(|e| CliError::Input(e.to_string()))?;
    let emulator = vinescan_simulator::GrblEmulator::standalone(&cfg)
        .map_err(|e| CliError::Input(format!("--pty {}: {e}", args.pty.display())))?;
    eprintln!(
        "vinescan sim grbl: GRBL 1.1 on {} (Ctrl-C to stop)",
        emulator.path().display()
    );
    let signal = crate::cli::shutdown_signal().await;
    eprintln!("vinescan sim grbl: {}; stopping", signal.reason());
    emulator.stop();
    Ok(ExitCode::SUCCESS)
}

/// `vinescan ctl`.
pub async fn ctl(args: CtlArgs) -> Result<ExitCode, CliError> {
    let (rig, endpoint) = match (&args.rig, &args.connect, &args.config) {
        (Some(rig), Some(endpoint), None) => (rig.clone(), endpoint.clone()),
        (rig, endpoint, config) => {
            let path = config
                .clone()
                .unwrap_or_else(|| std::path::PathBuf::from("configs/sim.toml"));
            let loaded = crate::config_file::load(&path).map_err(CliError::Config)?;
            let cfg = &loaded.config;
            let rig = rig.clone().unwrap_or_else(|| cfg.rig.name.clone());
            let endpoint = match endpoint {
                Some(e) => e.clone(),
                None => cfg.zenoh.listen.first().cloned().ok_or_else(|| {
                    CliError::Input(format!(
                        "{}: zenoh.listen is empty; pass --connect tcp/HOST:PORT",
                        path.display()
                    ))
                })?,
            };
            (rig, endpoint)
        }
    };
    vinescan_protocol::topics::validate_rig_name(&rig)
        .map_err(|r| CliError::Input(format!("--rig: {r}")))?;
    vinescan_protocol::config::zenoh::check_endpoint(&endpoint)
        .map_err(|r| CliError::Input(format!("--connect: {r}")))?;
    let client = vinescan_protocol::config::ZenohConfig {
        enabled: true,
        mode: ZenohMode::Client,
        listen: vec![],
        connect: vec![endpoint.clone()],
        multicast_scouting: false,
        live_queue_depth: 1,
        auth: vinescan_protocol::config::ZenohAuth {
            user: args.user.clone(),
            password_file: args.password_file.clone(),
            ..Default::default()
        },
        tls: match (&args.tls_ca, &args.tls_cert, &args.tls_key) {
            (Some(ca), Some(cert), Some(key)) => Some(vinescan_protocol::config::ZenohTls {
                ca: ca.clone(),
                cert: cert.clone(),
                key: key.clone(),
                require_client_certs: true,
            }),
            _ => None,
        },
        ..Default::default()
    };
    client
        .validate()
        .map_err(|e| CliError::Input(format!("vinescan ctl: {e}")))?;
    let (key, body) = match &args.verb {
        CtlVerb::Start(p) => (
            ControlVerb::Start.key_expr(&rig),
            serde_json::to_vec(&p.overrides()).map_err(anyhow::Error::from)?,
        ),
        CtlVerb::Pause => (ControlVerb::Pause.key_expr(&rig), vec![]),
        CtlVerb::Resume => (ControlVerb::Resume.key_expr(&rig), vec![]),
        CtlVerb::Abort => (ControlVerb::Abort.key_expr(&rig), vec![]),
        CtlVerb::Status => (ControlVerb::Status.key_expr(&rig), vec![]),
        CtlVerb::Gantry { command } => {
            let op = command.op()?;
            (op.verb().key_expr(&rig), op.body())
        }
    };
    let session = crate::live::open_session(&client, &rig)
        .await
        .with_context(|| {
            format!("no vinescan daemon or scan reachable at {endpoint} for rig `{rig}`")
        })?;
    query(&args, &rig, &endpoint, session, key, body).await
}

/// Sends one control query and prints the reply (exit 1 unless it says `ok`).
async fn query(
    args: &CtlArgs,
    rig: &str,
    endpoint: &str,
    session: zenoh::Session,
    key: String,
    body: Vec<u8>,
) -> Result<ExitCode, CliError> {
    let replies = session
        .get(key.clone())
        .payload(body)
        .timeout(Duration::from_secs_f64(args.timeout_s))
        .await
        .map_err(zerr)
        .with_context(|| format!("querying {key}"))?;
    let mut answered = None;
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => {
                let text = String::from_utf8_lossy(&sample.payload().to_bytes()).into_owned();
                answered = Some(text);
                break;
            }
            Err(e) => {
                answered = Some(format!(
                    "{{\"ok\":false,\"error\":{}}}",
                    serde_json::to_string(&String::from_utf8_lossy(&e.payload().to_bytes()))
                        .unwrap_or_default()
                ));
            }
        }
    }
    let _ = session.close().await;
    let Some(text) = answered else {
        return Err(CliError::Other(anyhow::anyhow!(
            "no reply on {key} within {} s: is a vinescan daemon or scan running for rig `{rig}` at {endpoint}?",
            args.timeout_s
        )));
    };
    let value: serde_json::Value =
        serde_json::from_str(&text).unwrap_or(serde_json::Value::String(text));
    let pretty = if std::io::stdout().is_terminal() {
        serde_json::to_string_pretty(&value)
    } else {
        serde_json::to_string(&value)
    }
    .map_err(anyhow::Error::from)?;
    println!("{pretty}");
    let ok = value.get("ok").and_then(|v| v.as_bool()).unwrap_or(false);
    Ok(if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    })
}
