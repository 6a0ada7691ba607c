//! What each subcommand does.

use crate::cli::{
    summary_json, CliError, CtlArgs, CtlVerb, DaemonArgs, OnFault, PlanArgs, ScanArgs, ScanRequest,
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

/// `vinescan scan`: exit 0 when every point was recorded, 130 when interrupted, 1 when
/// the scan failed or was aborted, 2 for bad input.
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
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let flag = interrupted.clone();
    let outcome = crate::cli::run_scan(req, async move {
        crate::cli::shutdown_signal().await;
        flag.store(true, std::sync::atomic::Ordering::SeqCst);
        eprintln!("vinescan: interrupted; closing the recording (Ctrl-C again to quit at once)");
        tokio::spawn(async {
            crate::cli::shutdown_signal().await;
            std::process::exit(130);
        });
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
    if outcome.finished() {
        Ok(ExitCode::SUCCESS)
    } else if interrupted.load(std::sync::atomic::Ordering::SeqCst)
        && outcome.report.state == ScanState::Aborted
    {
        Ok(ExitCode::from(130))
    } else {
        Ok(ExitCode::FAILURE)
    }
}

/// `vinescan bench`: the scan, then throughput and peak memory on stderr (and the usual
/// JSON with `--json`).
pub async fn bench(mut args: ScanArgs) -> Result<ExitCode, CliError> {
    let json = args.json;
    args.json = false;
    let loaded = crate::cli::load_config(&args.config)?;
    let req = ScanRequest {
        loaded,
        overrides: args.plan.overrides(),
        out: args.out.clone(),
        fault_policy: FaultPolicy::Abort,
        progress: false,
    };
    let outcome = crate::cli::run_scan(req, crate::cli::shutdown_signal()).await?;
    let s = summary_json(&outcome);
    let mb = outcome.bytes as f64 / 1e6;
    let rss = crate::progress::peak_rss_mib().map_or("unknown".into(), |m| format!("{m:.0} MiB"));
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
    if !loaded.config.zenoh.enabled {
        return Err(CliError::Other(anyhow::anyhow!(
            "{}: zenoh.enabled is false, but the daemon is steered over Zenoh",
            args.config.config.display()
        )));
    }
    let rig_name = loaded.config.rig.name.clone();
    let rig = Rig::open(loaded, args.out.clone(), FaultPolicy::Suspend).await?;
    crate::control::serve(rig.clone()).await?;
    let listen = rig.loaded().config.zenoh.listen.clone();
    eprintln!("vinescan daemon: rig `{rig_name}` listening on {listen:?}; control on vinescan/{rig_name}/control/*");
    crate::cli::shutdown_signal().await;
    eprintln!("vinescan daemon: shutting down");
    if rig
        .command(crate::engine::Command::Abort("daemon shutting down".into()))
        .await
        .is_ok()
    {
        // Wait for the scan to close its file: the devices come back when it has.
        let mut status = rig.status();
        let _ = tokio::time::timeout(Duration::from_secs(30), async {
            loop {
                if crate::status_json::is_terminal(status.borrow().state) {
                    break;
                }
                if status.changed().await.is_err() {
                    break;
                }
            }
        })
        .await;
        tokio::time::sleep(Duration::from_millis(200)).await;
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

/// `vinescan ctl`.
pub async fn ctl(args: CtlArgs) -> Result<ExitCode, CliError> {
    let loaded = crate::config_file::load(&args.config).map_err(CliError::Config)?;
    let cfg = &loaded.config;
    let rig = args.rig.clone().unwrap_or_else(|| cfg.rig.name.clone());
    let endpoint = match &args.connect {
        Some(e) => e.clone(),
        None => cfg
            .zenoh
            .listen
            .first()
            .cloned()
            .context("the config has no zenoh.listen endpoint; pass --connect")?,
    };
    let client = vinescan_protocol::config::ZenohConfig {
        enabled: true,
        mode: ZenohMode::Client,
        listen: vec![],
        connect: vec![endpoint.clone()],
        multicast_scouting: false,
        live_queue_depth: 1,
    };
    let session = crate::live::open_session(&client).await.with_context(|| {
        format!("no vinescan daemon or scan reachable at {endpoint} for rig `{rig}`")
    })?;
    let (verb, body) = match &args.verb {
        CtlVerb::Start(p) => (
            ControlVerb::Start,
            serde_json::to_vec(&p.overrides()).map_err(anyhow::Error::from)?,
        ),
        CtlVerb::Pause => (ControlVerb::Pause, vec![]),
        CtlVerb::Resume => (ControlVerb::Resume, vec![]),
        CtlVerb::Abort => (ControlVerb::Abort, vec![]),
        CtlVerb::Status => (ControlVerb::Status, vec![]),
    };
    let key = verb.key_expr(&rig);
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
