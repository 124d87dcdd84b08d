//! The log is real: with the process's subscriber installed, an internal error is
//! logged at ERROR with a request id, and the 500 answer that says "see the server
//! log" carries the same id.

#![allow(clippy::unwrap_used)] // test helpers below unwrap like the tests do

mod service_support;

use std::io::Write;
use std::sync::{Arc, Mutex};

use cloudpilot::logging::{LogFormat, parse_filter, subscriber};
use cloudpilot::service::ServiceConfig;
use service_support::stub::StubFactory;
use service_support::*;

#[derive(Clone, Default)]
struct Captured(Arc<Mutex<Vec<u8>>>);

impl Write for Captured {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(buf);
        Ok(buf.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn a_500_answer_carries_the_request_id_of_its_error_log_line() {
    let captured = Captured::default();
    let writer = captured.clone();
    tracing::subscriber::set_global_default(subscriber(
        LogFormat::Json,
        parse_filter("info").unwrap(),
        move || writer.clone(),
    ))
    .unwrap();
    let s = Server::start(ServiceConfig::default(), Arc::new(StubFactory)).await;
    // The database goes away under the running server: its queries fail inside.
    s.state.store().close().await;
    let answer = http(s.addr, "GET", "/api/flights", Some(OPERATOR), None).await;
    assert_eq!(answer.status, 500);
    let body = answer.json();
    assert_eq!(body["error"], "internal");
    let id = body["request_id"].as_str().unwrap().to_owned();
    assert_eq!(id.len(), 16, "{body}");
    assert!(body["message"].as_str().unwrap().contains(&id), "{body}");
    // No database detail in the answer.
    assert!(!answer.body.to_lowercase().contains("pool"), "{body}");

    let log = String::from_utf8(captured.0.lock().unwrap().clone()).unwrap();
    let line = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .find(|l| l["fields"]["request_id"] == id.as_str())
        .unwrap_or_else(|| panic!("no log line with request id {id}:\n{log}"));
    assert_eq!(line["level"], "ERROR");
    // The log line has what the answer leaves out: the database's own words.
    assert!(
        line["fields"]["detail"]
            .as_str()
            .unwrap()
            .contains("closed"),
        "{line}"
    );
    s.shutdown.cancel();
}
