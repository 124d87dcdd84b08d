//! How a long-running command ends: on Ctrl-C, or after a given time.

/// Waits for Ctrl-C, or `duration_secs` when given (whichever comes first).
pub async fn ctrl_c_or_after(duration_secs: Option<f64>) {
    let ctrl_c = async {
        if tokio::signal::ctrl_c().await.is_err() {
            std::future::pending::<()>().await;
        }
    };
    match duration_secs {
        Some(secs) => {
            tokio::select! {
                _ = tokio::time::sleep(std::time::Duration::from_secs_f64(secs.max(0.0))) => {}
                _ = ctrl_c => {}
            }
        }
        None => ctrl_c.await,
    }
}
