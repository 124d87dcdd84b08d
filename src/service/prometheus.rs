//! `GET /metrics`: the service's metrics in Prometheus's text exposition format
//! (version 0.0.4), read at each scrape from the one set of counters
//! ([`super::metrics`], the flight-log writer, the faults) and the fleet's statuses.
//! The metric names and what they mean are listed in docs/metrics.md.
//!
//! It asks for the operator token like the rest of the API (`Authorization: Bearer`,
//! Prometheus's `authorization` scrape setting): the service faces the internet, and
//! the metrics name every UAV.

use axum::extract::State;
use axum::http::HeaderValue;
use axum::http::header::CONTENT_TYPE;
use axum::response::{IntoResponse, Response};
use prometheus_client::collector::Collector;
use prometheus_client::encoding::{DescriptorEncoder, EncodeMetric, NoLabelSet};
use prometheus_client::metrics::MetricType;
use prometheus_client::metrics::counter::ConstCounter;
use prometheus_client::metrics::gauge::ConstGauge;
use prometheus_client::registry::Registry;

use super::access::Operator;
use super::error::ApiError;
use super::histogram::HistogramSnapshot;
use super::metrics::{MetricsSnapshot, SocketKind, Totals};
use super::state::AppState;
use super::status::UavStatus;
use crate::ncs::messages::FailsafeStatus;

/// The prefix of every metric's name.
pub const PREFIX: &str = "cloudpilot";

/// The service's metrics in Prometheus's text format (version 0.0.4): sessions, links,
/// horizons, solve-time and tick-to-horizon histograms, τu/τd per UAV, failsafes, the
/// flight log's rows, GP refits, WebSockets (docs/metrics.md).
#[utoipa::path(get, path = "/metrics", tag = "service",
    responses((status = 200, content_type = "text/plain; version=0.0.4; charset=utf-8", body = String),
        (status = 401, body = super::error::ErrorBody)),
    security(("bearer" = [])))]
pub async fn get_metrics(_: Operator, State(state): State<AppState>) -> Response {
    let scrape = Scrape {
        snapshot: state.metrics(),
        totals: state.metric_totals(),
        uavs: state.fleet_status(),
    };
    match exposition(scrape) {
        Ok(text) => (
            [(
                CONTENT_TYPE,
                HeaderValue::from_static(
                    prometheus_client::encoding::prometheus_text::CONTENT_TYPE,
                ),
            )],
            text,
        )
            .into_response(),
        Err(std::fmt::Error) => {
            ApiError::Internal("could not encode the metrics".into()).into_response()
        }
    }
}

/// What one scrape reads.
#[derive(Debug)]
struct Scrape {
    snapshot: MetricsSnapshot,
    totals: Totals,
    uavs: Vec<UavStatus>,
}

/// The text exposition of `scrape`.
fn exposition(scrape: Scrape) -> Result<String, std::fmt::Error> {
    let mut registry = Registry::with_prefix(PREFIX);
    registry.register_collector(Box::new(scrape));
    let mut text = String::new();
    prometheus_client::encoding::prometheus_text::encode(&mut text, &registry)?;
    Ok(text)
}

type Encoded = Result<(), std::fmt::Error>;

fn counter(enc: &mut DescriptorEncoder, name: &str, help: &str, value: u64) -> Encoded {
    let c = ConstCounter::new(value);
    c.encode(enc.encode_descriptor(name, help, None, c.metric_type())?)
}

fn gauge(enc: &mut DescriptorEncoder, name: &str, help: &str, value: f64) -> Encoded {
    let g = ConstGauge::new(value);
    g.encode(enc.encode_descriptor(name, help, None, g.metric_type())?)
}

/// A family of gauges by one label.
fn gauges<'a>(
    enc: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    label: &str,
    values: impl IntoIterator<Item = (&'a str, f64)>,
) -> Encoded {
    let values = values.into_iter().map(|(k, v)| (k, ConstGauge::new(v)));
    family(enc, name, help, MetricType::Gauge, label, values)
}

/// A family of counters by one label.
fn counters<'a>(
    enc: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    label: &str,
    values: impl IntoIterator<Item = (&'a str, u64)>,
) -> Encoded {
    let values = values.into_iter().map(|(k, v)| (k, ConstCounter::new(v)));
    family(enc, name, help, MetricType::Counter, label, values)
}

/// One metric of `metric_type` by `label`: a sample per `(label value, metric)`.
fn family<'a, M: EncodeMetric>(
    enc: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    metric_type: MetricType,
    label: &str,
    values: impl Iterator<Item = (&'a str, M)>,
) -> Encoded {
    let mut m = enc.encode_descriptor(name, help, None, metric_type)?;
    for (key, metric) in values {
        metric.encode(m.encode_family(&[(label, key)])?)?;
    }
    Ok(())
}

fn histogram(
    enc: &mut DescriptorEncoder,
    name: &str,
    help: &str,
    h: &HistogramSnapshot,
) -> Encoded {
    enc.encode_descriptor(name, help, None, MetricType::Histogram)?
        .encode_histogram::<NoLabelSet>(h.sum_secs, h.count, &h.buckets, None)
}

impl Collector for Scrape {
    fn encode(&self, mut enc: DescriptorEncoder) -> Encoded {
        let (s, t) = (&self.snapshot, &self.totals);
        let enc = &mut enc;
        gauge(
            enc,
            "sessions",
            "Registered UAV sessions.",
            s.sessions as f64,
        )?;
        let up = self.uavs.iter().filter(|u| u.connected).count();
        gauge(enc, "links_up", "UAVs with a link attached.", up as f64)?;
        counter(enc, "ticks", "Control ticks run.", t.ticks)?;
        counter(
            enc,
            "horizons_sent",
            "Control ticks that sent a horizon.",
            t.horizons,
        )?;
        counter(
            enc,
            "late_ticks",
            "Ticks whose tick-to-horizon latency exceeded the control period.",
            t.late_ticks,
        )?;
        histogram(
            enc,
            "solve_seconds",
            "The control logic's time (the MPC solve) of ticks that sent a horizon, s.",
            &t.solve,
        )?;
        histogram(
            enc,
            "tick_to_horizon_seconds",
            "From a tick firing to its horizon queued for the UAV, s.",
            &t.tick_to_horizon,
        )?;
        gauges(
            enc,
            "uav_link_up",
            "1 while the UAV's link is attached, else 0.",
            "uav",
            self.uavs
                .iter()
                .map(|u| (u.id.as_str(), f64::from(u8::from(u.connected)))),
        )?;
        gauges(
            enc,
            "uav_uplink_delay_seconds",
            "The UAV's estimated uplink delay τu, s.",
            "uav",
            self.uavs
                .iter()
                .filter_map(|u| Some((u.id.as_str(), u.session.tau_u_secs?))),
        )?;
        gauges(
            enc,
            "uav_downlink_delay_seconds",
            "The UAV's estimated downlink delay τd, s.",
            "uav",
            self.uavs
                .iter()
                .filter_map(|u| Some((u.id.as_str(), u.session.tau_d_secs?))),
        )?;
        gauges(
            enc,
            "uav_failsafe",
            "1 while the UAV last reported a failsafe (hold or landing), else 0.",
            "uav",
            self.uavs.iter().map(|u| {
                let on = u.session.failsafe.is_some_and(|f| f != FailsafeStatus::Off);
                (u.id.as_str(), f64::from(u8::from(on)))
            }),
        )?;
        counters(
            enc,
            "failsafes",
            "Failsafes the UAVs reported entering, by status.",
            "status",
            [("hold", t.failsafes_hold), ("landing", t.failsafes_landing)],
        )?;
        counter(
            enc,
            "log_rows_written",
            "Flight-log records written to SQLite.",
            s.log_written,
        )?;
        counter(
            enc,
            "log_rows_dropped",
            "Flight-log records dropped because the writer's queue was full.",
            s.log_dropped,
        )?;
        counter(
            enc,
            "log_rows_failed",
            "Flight-log records whose write failed.",
            s.log_failed,
        )?;
        counters(
            enc,
            "gp_refits",
            "Live GP refits finished, by outcome of the adoption gate.",
            "outcome",
            [
                ("adopted", t.refits_adopted),
                ("rejected", t.refits_rejected),
            ],
        )?;
        gauges(
            enc,
            "websocket_connections",
            "Open WebSockets, by kind.",
            "kind",
            SocketKind::ALL
                .iter()
                .zip(t.sockets)
                .map(|(k, n)| (k.name(), n as f64)),
        )?;
        counter(
            enc,
            "faults",
            "Faults raised (log writer failing or dropping, session panics).",
            s.faults,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::service::histogram::Histogram;
    use crate::service::status::SessionStatus;

    fn uav(id: &str, connected: bool, tau_u_secs: Option<f64>) -> UavStatus {
        UavStatus {
            id: id.into(),
            connected,
            last_seen_secs_ago: None,
            flight_id: None,
            priority: 0,
            separation_alarmed: false,
            session: SessionStatus {
                tau_u_secs,
                tau_d_secs: tau_u_secs.map(|t| t / 2.0),
                failsafe: (!connected).then_some(FailsafeStatus::Hold),
                ..SessionStatus::default()
            },
        }
    }

    /// The sample lines of the exposition: `name{labels} value`.
    fn samples(text: &str) -> Vec<(String, f64)> {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| {
                let (name, value) = l.rsplit_once(' ').unwrap();
                (name.to_owned(), value.parse().unwrap())
            })
            .collect()
    }

    #[test]
    fn every_value_is_exported_under_its_name() {
        let h = Histogram::default();
        h.observe(800);
        h.observe(3_000_000);
        let text = exposition(Scrape {
            snapshot: MetricsSnapshot {
                sessions: 2,
                log_written: 40,
                log_dropped: 3,
                log_failed: 1,
                faults: 5,
                ..MetricsSnapshot::default()
            },
            totals: Totals {
                ticks: 11,
                horizons: 10,
                late_ticks: 1,
                tick_to_horizon: h.snapshot(),
                solve: Histogram::default().snapshot(),
                failsafes_hold: 2,
                failsafes_landing: 1,
                refits_adopted: 4,
                refits_rejected: 6,
                sockets: [1, 2, 0],
            },
            uavs: vec![uav("uav-1", true, Some(0.05)), uav("uav-2", false, None)],
        })
        .unwrap();
        let got = samples(&text);
        let value = |name: &str| {
            got.iter()
                .find(|(n, _)| n == name)
                .map(|(_, v)| *v)
                .unwrap_or_else(|| panic!("{name} missing in\n{text}"))
        };
        for (name, expected) in [
            ("cloudpilot_sessions", 2.0),
            ("cloudpilot_links_up", 1.0),
            ("cloudpilot_ticks_total", 11.0),
            ("cloudpilot_horizons_sent_total", 10.0),
            ("cloudpilot_late_ticks_total", 1.0),
            ("cloudpilot_tick_to_horizon_seconds_count", 2.0),
            ("cloudpilot_tick_to_horizon_seconds_sum", 3.0008),
            (
                "cloudpilot_tick_to_horizon_seconds_bucket{le=\"0.0005\"}",
                0.0,
            ),
            (
                "cloudpilot_tick_to_horizon_seconds_bucket{le=\"0.001\"}",
                1.0,
            ),
            ("cloudpilot_tick_to_horizon_seconds_bucket{le=\"2\"}", 1.0),
            (
                "cloudpilot_tick_to_horizon_seconds_bucket{le=\"+Inf\"}",
                2.0,
            ),
            ("cloudpilot_solve_seconds_count", 0.0),
            ("cloudpilot_uav_link_up{uav=\"uav-1\"}", 1.0),
            ("cloudpilot_uav_link_up{uav=\"uav-2\"}", 0.0),
            ("cloudpilot_uav_uplink_delay_seconds{uav=\"uav-1\"}", 0.05),
            (
                "cloudpilot_uav_downlink_delay_seconds{uav=\"uav-1\"}",
                0.025,
            ),
            ("cloudpilot_uav_failsafe{uav=\"uav-1\"}", 0.0),
            ("cloudpilot_uav_failsafe{uav=\"uav-2\"}", 1.0),
            ("cloudpilot_failsafes_total{status=\"hold\"}", 2.0),
            ("cloudpilot_failsafes_total{status=\"landing\"}", 1.0),
            ("cloudpilot_log_rows_written_total", 40.0),
            ("cloudpilot_log_rows_dropped_total", 3.0),
            ("cloudpilot_log_rows_failed_total", 1.0),
            ("cloudpilot_gp_refits_total{outcome=\"adopted\"}", 4.0),
            ("cloudpilot_gp_refits_total{outcome=\"rejected\"}", 6.0),
            ("cloudpilot_websocket_connections{kind=\"uav\"}", 1.0),
            ("cloudpilot_websocket_connections{kind=\"operator\"}", 2.0),
            ("cloudpilot_websocket_connections{kind=\"replay\"}", 0.0),
            ("cloudpilot_faults_total", 5.0),
        ] {
            assert!(
                (value(name) - expected).abs() < 1e-9,
                "{name}: {}",
                value(name)
            );
        }
        // A UAV without a delay estimate has no τ sample (not a made-up 0).
        assert!(!text.contains("uav_uplink_delay_seconds{uav=\"uav-2\"}"));
        assert!(text.contains("# TYPE cloudpilot_tick_to_horizon_seconds histogram"));
    }
}
