//! `companion report RUN_DIR --serve [ADDR:PORT]`: a finished run in the mission page,
//! read-only, until Ctrl-C (or SIGTERM / SIGHUP). See [`crate::web::finished`].

use anyhow::{Context, Result};
use std::io::Write;
use std::net::SocketAddr;
use std::path::Path;
use tracing::info;

/// `--serve` without a value: this computer only (a finished run holds nothing to act on,
/// but its track is still the survey's; `--serve 0.0.0.0:8720` shows it on the network).
pub const DEFAULT_SERVE: &str = "127.0.0.1:8720";

/// Reads `run_dir` (a clear error naming the file when it is not a finished run), serves
/// it on `addr` and waits for a stop signal. Exit 0.
pub async fn serve(run_dir: &Path, addr: SocketAddr) -> Result<i32> {
    let run = crate::web::finished::FinishedRun::load(run_dir)?;
    let h = crate::web::finished::serve(addr, &run)
        .await
        .with_context(|| format!("--serve {addr}: cannot serve the page"))?;
    let _ = writeln!(
        std::io::stdout(),
        "report page: http://{}/  ({}: {}; read-only, Ctrl-C to stop)",
        h.addr,
        run.report.workspace,
        run.verdict
    );
    let _ = std::io::stdout().flush();
    info!(addr = %h.addr, run = %run_dir.display(), "finished run served");
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
    let mut hup = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::hangup())?;
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
        _ = hup.recv() => {}
    }
    h.shutdown().await;
    Ok(0)
}
