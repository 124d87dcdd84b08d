//! `cloudpilot swarm`: flies a fleet of simulated UAVs against a server
//! ([`crate::uav::swarm`]) until Ctrl-C, SIGTERM or `--duration`; prints what it did
//! as one JSON line.

use std::path::PathBuf;

use anyhow::Context;
use tokio_util::sync::CancellationToken;

use crate::shutdown::stop_signal_or_after;
use crate::uav::swarm::{SwarmSettings, parse_token_file, register_fleet, run_swarm};

/// Arguments of `cloudpilot swarm`.
#[derive(Debug, clap::Args)]
#[command(group(clap::ArgGroup::new("credentials").required(true).args(["token_file", "operator_token"])))]
pub struct SwarmArgs {
    /// Server base URL, `ws://HOST:PORT`.
    #[arg(long)]
    pub server: String,
    /// UAVs to fly: the first N of the token file (default all of them), or N to
    /// register with `--operator-token`.
    #[arg(long)]
    pub uavs: Option<usize>,
    /// The UAVs' ids and tokens, one `ID TOKEN` per line.
    #[arg(long)]
    pub token_file: Option<PathBuf>,
    /// Register `--uavs` UAVs `<--id-prefix>-<n>` with this operator token (each given
    /// its circle) and fly them.
    #[arg(long, env = "CLOUDPILOT_OPERATOR_TOKEN", hide_env_values = true)]
    pub operator_token: Option<String>,
    /// Id prefix of the UAVs registered with `--operator-token`.
    #[arg(long, default_value = "swarm")]
    pub id_prefix: String,
    /// Emulated one-way delay of each link, s.
    #[arg(long, default_value_t = 0.01)]
    pub delay: f64,
    /// UAVs per shard (one task each, one 100 Hz timer).
    #[arg(long, default_value_t = 250)]
    pub uavs_per_shard: usize,
    /// Stop after this many seconds (default: run until Ctrl-C or SIGTERM).
    #[arg(long)]
    pub duration: Option<f64>,
}

/// `cloudpilot swarm`.
pub fn run(args: &SwarmArgs) -> anyhow::Result<()> {
    super::runtime()?.block_on(async {
        let uavs = match (&args.token_file, &args.operator_token) {
            (Some(path), _) => {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                let mut uavs = parse_token_file(&text)
                    .with_context(|| format!("reading {}", path.display()))?;
                if let Some(n) = args.uavs {
                    anyhow::ensure!(
                        n <= uavs.len(),
                        "--uavs {n}: {} lists only {} UAVs",
                        path.display(),
                        uavs.len()
                    );
                    uavs.truncate(n);
                }
                uavs
            }
            (None, Some(token)) => {
                let n = args
                    .uavs
                    .context("--operator-token needs --uavs N: how many to register")?;
                register_fleet(&args.server, token, &args.id_prefix, n).await?
            }
            (None, None) => anyhow::bail!("give --token-file or --operator-token"),
        };
        let settings = SwarmSettings {
            server_url: args.server.clone(),
            uavs,
            link_delay_secs: args.delay,
            uavs_per_shard: args.uavs_per_shard,
        };
        let cancel = CancellationToken::new();
        let flying = run_swarm(&settings, cancel.clone());
        tokio::pin!(flying);
        let report = tokio::select! {
            ended = &mut flying => ended?,
            _ = stop_signal_or_after(args.duration) => {
                cancel.cancel();
                flying.await?
            }
        };
        println!("{}", serde_json::to_string(&report)?);
        Ok(())
    })
}
