//! docs/protocol.md, the OpenAPI document and the running service agree: every error
//! code the protocol has is documented, every route of the router is in the OpenAPI
//! document (REST) or its description (WebSockets), and real answers of a running
//! server validate against the document's schemas (a small JSON-schema check:
//! `$ref`, `type`, `properties`, `required`, `additionalProperties: false`, `oneOf`,
//! `items`, `enum`).

// Helpers in this file are test code too (allow-unwrap-in-tests covers only #[test] fns).
#![allow(clippy::unwrap_used)]

mod service_support;

use std::sync::Arc;

use cloudpilot::ncs::messages::ErrorCode;
use cloudpilot::service::ServiceConfig;
use serde_json::{Value, json};
use service_support::stub::StubFactory;
use service_support::*;

fn repo_file(path: &str) -> String {
    std::fs::read_to_string(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(path)).unwrap()
}

/// Every code, by an exhaustive match: a new variant does not compile until it is
/// listed here, and then must be documented.
fn every_error_code() -> Vec<ErrorCode> {
    let all = [
        ErrorCode::Malformed,
        ErrorCode::TooLarge,
        ErrorCode::BinaryFrame,
        ErrorCode::InvalidNumber,
        ErrorCode::InvalidField,
        ErrorCode::StampOutOfRange,
        ErrorCode::UnsupportedVersion,
        ErrorCode::UnexpectedMessage,
        ErrorCode::Unauthorized,
        ErrorCode::Forbidden,
        ErrorCode::Internal,
    ];
    for code in all {
        match code {
            ErrorCode::Malformed
            | ErrorCode::TooLarge
            | ErrorCode::BinaryFrame
            | ErrorCode::InvalidNumber
            | ErrorCode::InvalidField
            | ErrorCode::StampOutOfRange
            | ErrorCode::UnsupportedVersion
            | ErrorCode::UnexpectedMessage
            | ErrorCode::Unauthorized
            | ErrorCode::Forbidden
            | ErrorCode::Internal => {}
        }
    }
    all.to_vec()
}

/// Old docs: `binary_frame` was documented but the code had no such variant (the
/// service answered `malformed`); `unauthorized` was not in §6.
#[test]
fn every_protocol_error_code_is_documented() {
    let doc = repo_file("docs/protocol.md");
    for code in every_error_code() {
        let name = serde_json::to_value(code).unwrap();
        let row = format!("| `{}` |", name.as_str().unwrap());
        assert!(doc.contains(&row), "docs/protocol.md has no row {row}");
    }
}

/// The routes `app()` builds, read from its source (`.route("…"`).
fn router_paths() -> Vec<String> {
    let src = repo_file("src/service/mod.rs");
    src.split(".route(")
        .skip(1)
        .map(|rest| rest.trim_start().trim_start_matches('"'))
        .map(|rest| rest.split('"').next().unwrap().to_owned())
        .collect()
}

#[tokio::test]
async fn every_route_is_in_the_openapi_document() {
    let s = Server::start(ServiceConfig::default(), Arc::new(StubFactory)).await;
    let doc = http(s.addr, "GET", "/api/openapi.json", None, None)
        .await
        .json();
    let description = doc["info"]["description"].as_str().unwrap();
    let paths = router_paths();
    assert!(paths.len() >= 15, "{paths:?}");
    for path in paths {
        if path == "/api/openapi.json" || path == "/api/{*rest}" {
            continue;
        }
        if path.starts_with("/ws/") {
            assert!(description.contains(&path), "{path} not in the description");
        } else {
            assert!(
                doc["paths"][&path].is_object(),
                "{path} not in the OpenAPI paths"
            );
        }
    }
    s.stop().await;
}

/// Resolves `$ref`s of the document.
fn resolve<'a>(doc: &'a Value, schema: &'a Value) -> &'a Value {
    match schema["$ref"].as_str() {
        Some(r) => {
            let name = r.trim_start_matches("#/components/schemas/");
            resolve(doc, &doc["components"]["schemas"][name])
        }
        None => schema,
    }
}

fn type_matches(ty: &str, v: &Value) -> bool {
    match ty {
        "object" => v.is_object(),
        "array" => v.is_array(),
        "string" => v.is_string(),
        "number" => v.is_number(),
        "integer" => v.is_i64() || v.is_u64(),
        "boolean" => v.is_boolean(),
        "null" => v.is_null(),
        _ => false,
    }
}

/// Why `v` does not match `schema`, if it does not.
fn violation(doc: &Value, schema: &Value, v: &Value, at: &str) -> Option<String> {
    let schema = resolve(doc, schema);
    if let Some(options) = schema["oneOf"].as_array() {
        let fits = options
            .iter()
            .filter(|o| violation(doc, o, v, at).is_none())
            .count();
        return (fits != 1).then(|| format!("{at}: {fits} of oneOf match {v}"));
    }
    let types: Vec<&str> = match &schema["type"] {
        Value::String(t) => vec![t.as_str()],
        Value::Array(ts) => ts.iter().filter_map(Value::as_str).collect(),
        _ => vec![],
    };
    if !types.is_empty() && !types.iter().any(|t| type_matches(t, v)) {
        return Some(format!("{at}: {v} is not {types:?}"));
    }
    if let Some(values) = schema["enum"].as_array()
        && !v.is_null()
        && !values.contains(v)
    {
        return Some(format!("{at}: {v} not in {values:?}"));
    }
    if let Some(obj) = v.as_object() {
        let props = schema["properties"].as_object();
        for req in schema["required"].as_array().into_iter().flatten() {
            if !obj.contains_key(req.as_str().unwrap()) {
                return Some(format!("{at}: required `{req}` missing"));
            }
        }
        for (k, val) in obj {
            match props.and_then(|p| p.get(k)) {
                Some(p) => {
                    if let Some(e) = violation(doc, p, val, &format!("{at}.{k}")) {
                        return Some(e);
                    }
                }
                None if schema["additionalProperties"] == json!(false) || props.is_some() => {
                    return Some(format!("{at}: `{k}` is not in the schema"));
                }
                None => {}
            }
        }
    }
    if let (Some(items), Some(arr)) = (schema.get("items"), v.as_array()) {
        for (i, item) in arr.iter().enumerate() {
            if let Some(e) = violation(doc, items, item, &format!("{at}[{i}]")) {
                return Some(e);
            }
        }
    }
    None
}

fn response_schema<'a>(doc: &'a Value, path: &str, method: &str, status: &str) -> &'a Value {
    let content = &doc["paths"][path][method]["responses"][status]["content"];
    let schema = &content["application/json"]["schema"];
    assert!(
        schema.is_object(),
        "{method} {path} {status}: no JSON schema"
    );
    schema
}

fn assert_valid(doc: &Value, schema: &Value, v: &Value, what: &str) {
    if let Some(e) = violation(doc, schema, v, what) {
        panic!("{e}\n{v:#}");
    }
}

/// Old document: the trajectory (request and in the status) was a bare `object`, the
/// `failsafe` and `clock_offset_secs` descriptions said what the service did not do.
#[tokio::test]
async fn real_answers_validate_against_the_openapi_schemas() {
    let s = Server::start(ServiceConfig::default(), Arc::new(StubFactory)).await;
    let doc = http(s.addr, "GET", "/api/openapi.json", None, None)
        .await
        .json();

    // The validator refuses what it should, or the checks below would prove nothing.
    let status_schema = json!({"$ref": "#/components/schemas/UavStatus"});
    assert!(violation(&doc, &status_schema, &json!({"id": 1}), "x").is_some());
    let trajectory = json!({"$ref": "#/components/schemas/Trajectory"});
    let circle =
        json!({"kind":"circle","center_x_m":0.5,"center_y_m":0,"radius_m":0.5,"period_secs":10});
    assert!(violation(&doc, &trajectory, &circle, "t").is_none());
    let mut typo = circle.clone();
    typo["clockwise"] = json!(true);
    assert!(violation(&doc, &trajectory, &typo, "t").is_some());
    assert!(violation(&doc, &trajectory, &json!({"kind":"spiral"}), "t").is_some());

    // The request body's schema is the trajectory's, and the server agrees with it on
    // the typo: refused.
    let body = &doc["paths"]["/api/uavs/{id}/trajectory"]["put"]["requestBody"]["content"]["application/json"]
        ["schema"];
    assert!(violation(&doc, body, &circle, "body").is_none());
    assert!(violation(&doc, body, &typo, "body").is_some());

    let reg = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"a"}"#),
    )
    .await;
    assert_eq!(reg.status, 201);
    assert_valid(
        &doc,
        response_schema(&doc, "/api/uavs", "post", "201"),
        &reg.json(),
        "POST /api/uavs",
    );
    let refused = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(&typo.to_string()),
    )
    .await;
    assert_eq!(refused.status, 422, "{refused:?}");
    assert!(refused.body.contains("clockwise"), "{refused:?}");
    assert_valid(
        &doc,
        response_schema(&doc, "/api/uavs/{id}/trajectory", "put", "422"),
        &refused.json(),
        "422",
    );
    let put = http(
        s.addr,
        "PUT",
        "/api/uavs/a/trajectory",
        Some(OPERATOR),
        Some(&circle.to_string()),
    )
    .await;
    assert_eq!(put.status, 204);
    // The same circle for another UAV loses separation with `a`: a 409 with conflicts.
    let reg_b = http(
        s.addr,
        "POST",
        "/api/uavs",
        Some(OPERATOR),
        Some(r#"{"id":"b"}"#),
    )
    .await;
    assert_eq!(reg_b.status, 201);
    let conflict = http(
        s.addr,
        "PUT",
        "/api/uavs/b/trajectory",
        Some(OPERATOR),
        Some(&circle.to_string()),
    )
    .await;
    assert_eq!(conflict.status, 409, "{conflict:?}");
    assert_eq!(conflict.json()["conflicts"][0]["other_uav_id"], "a");
    assert_valid(
        &doc,
        response_schema(&doc, "/api/uavs/{id}/trajectory", "put", "409"),
        &conflict.json(),
        "409",
    );
    let wrapped = json!({ "trajectory": circle, "override": true });
    assert!(violation(&doc, body, &wrapped, "body").is_none());
    // A UAV that reported once, then a status with every field set.
    let token = reg.json()["token"].as_str().unwrap().to_owned();
    let mut ws = ws_connect(&s.ws_url("/ws/uav/a"), Some(&token))
        .await
        .unwrap();
    send_text(&mut ws, r#"{"type":"state","state":[0.1,0.2,0,0]}"#).await;
    next_of_type(&mut ws, "ack").await;

    for (path, status_path, what) in [
        ("/api/uavs/a", "/api/uavs/{id}", "GET /api/uavs/{id}"),
        ("/api/uavs", "/api/uavs", "GET /api/uavs"),
        ("/api/flights", "/api/flights", "GET /api/flights"),
        ("/api/metrics", "/api/metrics", "GET /api/metrics"),
    ] {
        let a = http(s.addr, "GET", path, Some(OPERATOR), None).await;
        assert_eq!(a.status, 200, "{what}");
        assert_valid(
            &doc,
            response_schema(&doc, status_path, "get", "200"),
            &a.json(),
            what,
        );
    }
    // The flight row is written by the log writer's next transaction: flush it
    // before asking for the list.
    s.state.log().flush().await.unwrap();
    let flights = http(s.addr, "GET", "/api/flights", Some(OPERATOR), None)
        .await
        .json();
    let id = flights[0]["id"].as_i64().unwrap();
    let samples = http(
        s.addr,
        "GET",
        &format!("/api/flights/{id}/samples"),
        Some(OPERATOR),
        None,
    )
    .await;
    assert_valid(
        &doc,
        response_schema(&doc, "/api/flights/{id}/samples", "get", "200"),
        &samples.json(),
        "samples",
    );
    let unauthorized = http(s.addr, "GET", "/api/uavs", None, None).await;
    assert_valid(
        &doc,
        response_schema(&doc, "/api/uavs", "get", "401"),
        &unauthorized.json(),
        "401",
    );

    // The descriptions say what the service does.
    let session = &doc["components"]["schemas"]["SessionStatus"]["properties"];
    let offset = session["clock_offset_secs"]["description"]
        .as_str()
        .unwrap();
    assert!(offset.contains("server − uav"), "{offset}");
    let failsafe = session["failsafe"]["description"].as_str().unwrap();
    assert!(failsafe.contains("last reported"), "{failsafe}");
    assert!(!failsafe.contains("link_lost"));
    s.stop().await;
}
