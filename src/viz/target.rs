//! Where a [`RerunSink`](super::RerunSink) sends its data, parsed from the CLI's
//! `--rerun` value.

use std::path::PathBuf;
use std::str::FromStr;

/// The default URL of `connect`: a rerun viewer (or `rerun --serve`) on this machine,
/// `rerun+http://127.0.0.1:9876/proxy` for the pinned rerun version.
pub const DEFAULT_CONNECT_URL: &str = "rerun+http://127.0.0.1:9876/proxy";

/// Checks a `connect:` URL: with the rerun SDK built in, with rerun's own parser (only
/// proxy endpoints take a logging stream); without it, by shape only (the sink cannot
/// be opened in such a build anyway).
fn check_proxy_url(url: &str) -> Result<(), String> {
    #[cfg(feature = "rerun")]
    {
        re_sdk::external::re_uri::ProxyUri::from_str(url)
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
    #[cfg(not(feature = "rerun"))]
    {
        let rest = ["rerun+http://", "rerun+https://", "rerun://"]
            .iter()
            .find_map(|scheme| url.strip_prefix(scheme))
            .ok_or("the scheme must be rerun+http://, rerun+https:// or rerun://")?;
        match rest.split_once('/') {
            Some((host, "proxy")) if !host.is_empty() => Ok(()),
            _ => Err("expected HOST:PORT/proxy after the scheme".to_owned()),
        }
    }
}

/// The destination of a rerun stream.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunTarget {
    /// Write an `.rrd` file (`save:PATH.rrd`); open it later with `rerun PATH.rrd`.
    Save(PathBuf),
    /// Stream over gRPC to a running viewer (`connect` or `connect:URL`), at
    /// [`DEFAULT_CONNECT_URL`] unless a URL is given.
    Connect(String),
}

/// Why a `--rerun` value was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RerunTargetError {
    /// Neither `save:` nor `connect`.
    #[error(
        "unknown rerun target {0:?}: expected `save:PATH.rrd`, `connect` or `connect:URL` \
         (e.g. connect:{DEFAULT_CONNECT_URL})"
    )]
    Unknown(String),
    /// `save:` with no path after it.
    #[error("`save:` needs a file path, e.g. save:flight.rrd")]
    EmptyPath,
    /// `save:` with a path not ending in `.rrd`.
    #[error("rerun file {0:?} must end in .rrd (the viewer recognises files by it)")]
    NotRrd(String),
    /// `connect:` with a URL rerun cannot stream to.
    #[error(
        "bad rerun URL {url:?}: {reason} (expected e.g. {DEFAULT_CONNECT_URL}; \
         schemes rerun+http://, rerun+https://, rerun://, path /proxy)"
    )]
    BadUrl {
        /// The URL as given.
        url: String,
        /// What rerun's URL parser said.
        reason: String,
    },
}

impl FromStr for RerunTarget {
    type Err = RerunTargetError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let s = s.trim();
        if let Some(path) = s.strip_prefix("save:") {
            if path.is_empty() {
                return Err(RerunTargetError::EmptyPath);
            }
            if !path.ends_with(".rrd") {
                return Err(RerunTargetError::NotRrd(path.to_owned()));
            }
            return Ok(Self::Save(PathBuf::from(path)));
        }
        if s == "connect" {
            return Ok(Self::Connect(DEFAULT_CONNECT_URL.to_owned()));
        }
        if let Some(url) = s.strip_prefix("connect:") {
            // Parse with rerun's own parser so a bad URL fails at the CLI, not later in
            // the logger thread. Only proxy endpoints accept a logging stream.
            return match check_proxy_url(url) {
                Ok(()) => Ok(Self::Connect(url.to_owned())),
                Err(reason) => Err(RerunTargetError::BadUrl {
                    url: url.to_owned(),
                    reason,
                }),
            };
        }
        Err(RerunTargetError::Unknown(s.to_owned()))
    }
}

impl std::fmt::Display for RerunTarget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Save(path) => write!(f, "save:{}", path.display()),
            Self::Connect(url) => write!(f, "connect:{url}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accepts_save_with_rrd_path() {
        assert_eq!(
            "save:out/flight.rrd".parse::<RerunTarget>(),
            Ok(RerunTarget::Save(PathBuf::from("out/flight.rrd")))
        );
    }

    #[test]
    fn bare_connect_uses_the_default_url() {
        assert_eq!(
            "connect".parse::<RerunTarget>(),
            Ok(RerunTarget::Connect(
                "rerun+http://127.0.0.1:9876/proxy".to_owned()
            ))
        );
    }

    #[test]
    fn accepts_connect_with_proxy_url() {
        let url = "rerun+http://10.0.0.2:9000/proxy";
        assert_eq!(
            format!("connect:{url}").parse::<RerunTarget>(),
            Ok(RerunTarget::Connect(url.to_owned()))
        );
    }

    #[test]
    fn refuses_what_is_not_a_target() {
        for bad in ["", "save", "file:x.rrd", "connectx", "Save:x.rrd", "spawn"] {
            assert!(
                matches!(
                    bad.parse::<RerunTarget>(),
                    Err(RerunTargetError::Unknown(_))
                ),
                "{bad:?} should be refused as unknown"
            );
        }
    }

    #[test]
    fn refuses_save_without_rrd_path() {
        assert_eq!(
            "save:".parse::<RerunTarget>(),
            Err(RerunTargetError::EmptyPath)
        );
        assert_eq!(
            "save:flight.csv".parse::<RerunTarget>(),
            Err(RerunTargetError::NotRrd("flight.csv".to_owned()))
        );
    }

    #[test]
    fn refuses_urls_rerun_cannot_stream_to() {
        for bad in ["http://127.0.0.1:9876/proxy", "not a url", ""] {
            let got = format!("connect:{bad}").parse::<RerunTarget>();
            assert!(
                matches!(got, Err(RerunTargetError::BadUrl { .. })),
                "connect:{bad:?} should be refused, got {got:?}"
            );
        }
    }

    #[cfg(feature = "rerun")]
    #[test]
    fn the_default_url_is_the_pinned_sdks() {
        assert_eq!(DEFAULT_CONNECT_URL, re_sdk::DEFAULT_CONNECT_URL);
    }

    #[test]
    fn display_round_trips() {
        for s in ["save:a.rrd", "connect:rerun+http://127.0.0.1:9876/proxy"] {
            let t: RerunTarget = s.parse().expect("valid in this test");
            assert_eq!(t.to_string(), s);
            assert_eq!(t.to_string().parse::<RerunTarget>(), Ok(t));
        }
    }
}
