//! OpenAPI schemas of the core's types that the API shows. The core has no OpenAPI
//! dependency (it stays free of service crates), and a copy of its enums here would be a
//! second definition to keep in step; so each schema lists the values the core's own
//! serde names produce.

use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{
    AdditionalProperties, ArrayBuilder, Object, ObjectBuilder, OneOf, OneOfBuilder, Schema,
    SchemaType, Type,
};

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

/// The failsafe the UAV last reported, `null` when off: `"hold"` or `"landing"`.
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
            "The failsafe the UAV last reported (`null`: it reported `off`, flying the \
             server's horizons). While `connected` is false this is that last report, not \
             the present state",
        ))
        .build()
}

fn number(description: &str) -> Object {
    ObjectBuilder::new()
        .schema_type(Type::Number)
        .description(Some(description))
        .build()
}

/// One variant of a `kind`-tagged object: the tag, its fields (all required but
/// `optional`), nothing else.
fn variant(
    kind: &str,
    description: &str,
    fields: Vec<(&str, Schema)>,
    optional: &[&str],
) -> Object {
    let tag = ObjectBuilder::new()
        .schema_type(Type::String)
        .enum_values(Some([kind]))
        .build();
    let mut b = ObjectBuilder::new()
        .schema_type(Type::Object)
        .description(Some(description))
        .property("kind", tag)
        .required("kind")
        .additional_properties(Some(AdditionalProperties::<Schema>::FreeForm(false)));
    for (name, schema) in fields {
        b = b.property(name, schema);
        if !optional.contains(&name) {
            b = b.required(name);
        }
    }
    b.build()
}

/// The core's `Trajectory` (its serde form: tagged by `kind`, unknown fields refused).
/// `the_trajectory_schema_matches_the_core_serde_form` checks it against the type.
pub fn trajectory() -> OneOf {
    let pair = ArrayBuilder::new()
        .items(RefOr::T(Schema::Object(
            ObjectBuilder::new().schema_type(Type::Number).build(),
        )))
        .min_items(Some(2))
        .max_items(Some(2))
        .description(Some("`[x, y]`, m"));
    OneOfBuilder::new()
        .description(Some(
            "A desired trajectory; times are seconds since it was assigned. Validated against \
             the server's geofence and speed limit (422 with the reason)",
        ))
        .item(variant(
            "hover",
            "Hold a point",
            vec![
                ("x_m", number("Position to hold, m").into()),
                ("y_m", number("Position to hold, m").into()),
            ],
            &[],
        ))
        .item(variant(
            "circle",
            "`c + r·[cos(φ + 2πt/T), sin(φ + 2πt/T)]`, counter-clockwise",
            vec![
                ("center_x_m", number("Centre, m").into()),
                ("center_y_m", number("Centre, m").into()),
                ("radius_m", number("Radius, m").into()),
                ("period_secs", number("Period of one lap, s").into()),
                (
                    "phase_rad",
                    number("Phase at t = 0, rad (default 0)").into(),
                ),
            ],
            &["phase_rad"],
        ))
        .item(variant(
            "lemniscate",
            "Lemniscate of Gerono, `c + [a·sin(ωt), a·sin(ωt)·cos(ωt)]`, `ω = 2π/T`",
            vec![
                ("center_x_m", number("Centre, m").into()),
                ("center_y_m", number("Centre, m").into()),
                ("half_width_m", number("Half-width a, m").into()),
                (
                    "period_secs",
                    number("Period of one figure-eight, s").into(),
                ),
            ],
            &[],
        ))
        .item(variant(
            "waypoints",
            "Straight segments between waypoints at a constant speed; holds the last point",
            vec![
                (
                    "points",
                    ArrayBuilder::new()
                        .items(pair)
                        .min_items(Some(1))
                        .description(Some("The waypoints, at least one"))
                        .into(),
                ),
                ("speed_mps", number("Speed along the path, m/s").into()),
            ],
            &[],
        ))
        .build()
}

/// `Option<Trajectory>`: the trajectory, or `null`.
pub fn trajectory_or_null() -> Schema {
    let mut one_of = trajectory();
    one_of.items.push(RefOr::T(Schema::Object(
        ObjectBuilder::new().schema_type(Type::Null).build(),
    )));
    Schema::OneOf(one_of)
}

fn xy(description: &str) -> Schema {
    Schema::Array(
        ArrayBuilder::new()
            .items(RefOr::T(Schema::Object(
                ObjectBuilder::new().schema_type(Type::Number).build(),
            )))
            .min_items(Some(2))
            .max_items(Some(2))
            .description(Some(description))
            .build(),
    )
}

fn integer(description: &str) -> Object {
    ObjectBuilder::new()
        .schema_type(Type::Integer)
        .description(Some(description))
        .build()
}

/// The core's separation `Conflict` (its serde form): one UAV a new trajectory loses
/// separation with, at its closest approach.
/// `the_conflict_schema_matches_the_core_serde_form` checks it against the type.
pub fn conflict() -> Object {
    let fields: Vec<(&str, Schema)> = vec![
        (
            "other_uav_id",
            ObjectBuilder::new()
                .schema_type(Type::String)
                .description(Some("The other UAV"))
                .build()
                .into(),
        ),
        (
            "first_loss_server_nanos",
            integer("When the distance first drops below `required_m`, server clock, ns").into(),
        ),
        (
            "closest_server_nanos",
            integer("Time of the closest approach, server clock, ns").into(),
        ),
        (
            "closest_in_secs",
            number("Time of the closest approach, s from the check").into(),
        ),
        (
            "new_at_m",
            xy("Where the UAV being assigned is then, `[x, y]` m"),
        ),
        ("other_at_m", xy("Where the other UAV is then, `[x, y]` m")),
        ("distance_m", number("Their distance then, m").into()),
        (
            "required_m",
            number("The separation they need: d_min plus both tracking-error margins, m").into(),
        ),
    ];
    let mut b = ObjectBuilder::new()
        .schema_type(Type::Object)
        .description(Some(
            "A predicted loss of separation between the new trajectory and another UAV's",
        ))
        .additional_properties(Some(AdditionalProperties::<Schema>::FreeForm(false)));
    for (name, schema) in fields {
        b = b.property(name, schema).required(name);
    }
    b.build()
}

/// A list of [`conflict`]s (the 409 body's `conflicts`).
pub fn conflicts() -> Schema {
    Schema::Array(
        ArrayBuilder::new()
            .items(RefOr::T(Schema::Object(conflict())))
            .description(Some(
                "`separation_conflict` only: every UAV the trajectory loses separation with, \
                 in order of the closest approach",
            ))
            .build(),
    )
}

/// The body of `PUT /api/uavs/{id}/trajectory`: a trajectory, or
/// `{"trajectory": ..., "override": true}` to accept a separation conflict.
pub fn assign_request() -> OneOf {
    let wrapped = ObjectBuilder::new()
        .schema_type(Type::Object)
        .description(Some(
            "A trajectory with options: `override: true` accepts it although it loses \
             separation with other UAVs (recorded as a `separation_override` event)",
        ))
        .property("trajectory", Schema::OneOf(trajectory()))
        .required("trajectory")
        .property(
            "override",
            ObjectBuilder::new()
                .schema_type(Type::Boolean)
                .description(Some("Accept a separation conflict. Default false"))
                .build(),
        )
        .additional_properties(Some(AdditionalProperties::<Schema>::FreeForm(false)))
        .build();
    OneOfBuilder::new()
        .description(Some(
            "A trajectory (one of the `kind`s), or `{\"trajectory\", \"override\"}`",
        ))
        .item(Schema::OneOf(trajectory()))
        .item(wrapped)
        .build()
}

/// The assignment body's schema as a type, for `request_body`.
pub struct AssignRequestSchema;

impl utoipa::PartialSchema for AssignRequestSchema {
    fn schema() -> RefOr<Schema> {
        RefOr::T(Schema::OneOf(assign_request()))
    }
}

impl utoipa::ToSchema for AssignRequestSchema {
    fn name() -> std::borrow::Cow<'static, str> {
        "AssignTrajectory".into()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each variant's schema lists exactly the fields serde writes for it, and the
    /// required ones are those serde needs.
    #[test]
    fn the_trajectory_schema_matches_the_core_serde_form() {
        use crate::trajectory::Trajectory;
        let examples = [
            Trajectory::Hover { x_m: 1.0, y_m: 2.0 },
            Trajectory::Circle {
                center_x_m: 0.0,
                center_y_m: 0.0,
                radius_m: 0.5,
                period_secs: 10.0,
                phase_rad: 0.0,
            },
            Trajectory::Lemniscate {
                center_x_m: 0.0,
                center_y_m: 0.0,
                half_width_m: 0.5,
                period_secs: 10.0,
            },
            Trajectory::Waypoints {
                points: vec![[0.0, 0.0]],
                speed_mps: 0.5,
            },
        ];
        let schema = serde_json::to_value(trajectory()).unwrap();
        let variants = schema["oneOf"].as_array().unwrap();
        assert_eq!(variants.len(), examples.len());
        for (example, variant) in examples.iter().zip(variants) {
            let json = serde_json::to_value(example).unwrap();
            let mut written: Vec<&String> = json.as_object().unwrap().keys().collect();
            let mut listed: Vec<&String> =
                variant["properties"].as_object().unwrap().keys().collect();
            written.sort();
            listed.sort();
            assert_eq!(written, listed);
            assert_eq!(variant["properties"]["kind"]["enum"][0], json["kind"]);
            // Every required field is needed: without it serde refuses the object.
            for field in variant["required"].as_array().unwrap() {
                let mut less = json.clone();
                less.as_object_mut()
                    .unwrap()
                    .remove(field.as_str().unwrap());
                assert!(
                    serde_json::from_value::<Trajectory>(less).is_err(),
                    "{field}"
                );
            }
            // Unknown fields are refused, as `additionalProperties: false` says.
            let mut more = json.clone();
            more["clockwise"] = serde_json::json!(true);
            assert!(serde_json::from_value::<Trajectory>(more).is_err());
            assert_eq!(variant["additionalProperties"], false);
        }
    }

    #[test]
    fn the_conflict_schema_matches_the_core_serde_form() {
        let c = crate::separation::assignment::Conflict {
            other_uav_id: "b".into(),
            first_loss_server_nanos: 1,
            closest_server_nanos: 2,
            closest_in_secs: 0.5,
            new_at_m: [0.0, 1.0],
            other_at_m: [0.2, 1.0],
            distance_m: 0.2,
            required_m: 0.9,
        };
        let json = serde_json::to_value(&c).unwrap();
        let schema = serde_json::to_value(conflict()).unwrap();
        let mut written: Vec<&String> = json.as_object().unwrap().keys().collect();
        let mut listed: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        written.sort();
        listed.sort();
        assert_eq!(written, listed);
        assert_eq!(schema["required"].as_array().unwrap().len(), listed.len());
    }

    #[test]
    fn the_schemas_list_the_core_serde_names() {
        let json = serde_json::to_value(compensation_mode()).unwrap();
        assert_eq!(json["enum"], serde_json::json!(["none", "thesis", "exact"]));
        let json = serde_json::to_value(failsafe_on()).unwrap();
        assert_eq!(json["enum"], serde_json::json!(["hold", "landing"]));
    }
}
