//! The `vinescan` binary.

use clap::Parser;
use std::process::ExitCode;
use vinescan::cli::{Cli, CliCommand};
use vinescan::commands;

fn main() -> ExitCode {
    vinescan::malloc_arenas::cap();
    let cli = Cli::parse();
    tracing_subscriber::fmt()
        .with_writer(std::io::stderr)
        // No colour codes in redirected stderr (log files, CI output).
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_env("VINESCAN_LOG").unwrap_or_else(|_| {
                tracing_subscriber::EnvFilter::new(
                    "warn,zenoh=error,zenoh_link_commons=error,zenoh_transport=error",
                )
            }),
        )
        .init();
    let runtime = match tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
    {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: starting the async runtime: {e}");
            return ExitCode::FAILURE;
        }
    };
    let result = runtime.block_on(async {
        match cli.command {
            CliCommand::Scan(a) => commands::scan(a).await,
            CliCommand::Bench(a) => commands::bench(a).await,
            CliCommand::Daemon(a) => commands::daemon(a).await,
            CliCommand::Ctl(a) => commands::ctl(a).await,
            CliCommand::Plan(a) => commands::plan(a),
            CliCommand::Gantry(a) => commands::gantry(a).await,
            CliCommand::Daq(a) => vinescan::daq_ops::run(a).await,
            CliCommand::Camera(a) => vinescan::camera_ops::run(a).await,
            CliCommand::Process(a) => vinescan::process_ops::run(a),
            CliCommand::Recover(a) => vinescan::recover_ops::run(a),
            CliCommand::Certs(a) => vinescan::certs_ops::run(a),
            CliCommand::RouterConfig(a) => vinescan::router_config::run(a),
            CliCommand::Berries(a) => vinescan::berries_ops::run(a),
            CliCommand::Labels(a) => vinescan::labels_ops::run(a),
            CliCommand::BeamPattern(a) => vinescan::beam_pattern_ops::run(a),
            CliCommand::Sim { emulator } => commands::sim(emulator).await,
        }
    });
    // Don't wait for zenoh's background tasks.
    runtime.shutdown_timeout(std::time::Duration::from_millis(500));
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(e.exit_code())
        }
    }
}
