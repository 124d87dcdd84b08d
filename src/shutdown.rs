//! How a long-running command ends: on Ctrl-C (SIGINT), on SIGTERM (what a service
//! manager sends to stop a service), or after a given time.

/// Waits for Ctrl-C or SIGTERM, or `duration_secs` when given (whichever comes first).
/// Either signal starts the same orderly stop.
pub async fn stop_signal_or_after(duration_secs: Option<f64>) {
    match duration_secs {
        Some(secs) => {
            tokio::select! {
                _ = tokio::time::sleep(std::time::Duration::from_secs_f64(secs.max(0.0))) => {}
                _ = stop_signal() => {}
            }
        }
        None => stop_signal().await,
    }
}

/// The first of Ctrl-C and SIGTERM. A signal whose handler cannot be installed is
/// never awaited (the other still ends the wait).
async fn stop_signal() {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            tracing::warn!("cannot listen for Ctrl-C");
            std::future::pending::<()>().await;
        }
    };
    tokio::select! {
        _ = ctrl_c => tracing::info!("Ctrl-C: stopping"),
        _ = sigterm() => tracing::info!("SIGTERM: stopping"),
    }
}

#[cfg(unix)]
async fn sigterm() {
    use tokio::signal::unix::{SignalKind, signal};
    match signal(SignalKind::terminate()) {
        Ok(mut term) => {
            term.recv().await;
        }
        Err(e) => {
            tracing::warn!(error = %e, "cannot listen for SIGTERM");
            std::future::pending::<()>().await;
        }
    }
}

#[cfg(not(unix))]
async fn sigterm() {
    std::future::pending::<()>().await;
}
