//! OpenAPI schemas of the core's types that the API shows. The core has no OpenAPI
//! dependency (it stays free of service crates), and a copy of its enums here would be a
//! second definition to keep in step; so each schema lists the values the core's own
//! serde names produce.

use utoipa::openapi::schema::{Object, ObjectBuilder, SchemaType, Type};

use crate::ncs::CompensationMode;
use crate::ncs::messages::FailsafeStatus;

/// The JSON string serde writes for a unit variant.
fn serde_name<T: serde::Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default()
}

/// `CompensationMode`: `"none"`, `"thesis"` or `"exact"`.
pub fn compensation_mode() -> Object {
    ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some(CompensationMode::ALL.iter().map(serde_name)))
        .description(Some(
            "Delay compensation: `none` (the thesis's case (a): no compensation), `thesis` \
             (uplink by horizon indexing, downlink assuming u(k−i|k−i) was applied) or \
             `exact` (the downlink replays the inputs the UAV reports it applied)",
        ))
        .build()
}

/// The failsafe in force, `null` when off: `"hold"` or `"landing"`.
pub fn failsafe_on() -> Object {
    ObjectBuilder::new()
        .schema_type(SchemaType::from_iter([Type::String, Type::Null]))
        .enum_values(Some(
            FailsafeStatus::ALL
                .iter()
                .filter(|s| **s != FailsafeStatus::Off)
                .map(serde_name),
        ))
        .description(Some(
            "The UAV's failsafe in force (`null` when it flies the server's horizons)",
        ))
        .build()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_schemas_list_the_core_serde_names() {
        let json = serde_json::to_value(compensation_mode()).unwrap();
        assert_eq!(json["enum"], serde_json::json!(["none", "thesis", "exact"]));
        let json = serde_json::to_value(failsafe_on()).unwrap();
        assert_eq!(json["enum"], serde_json::json!(["hold", "landing"]));
    }
}
