//! `model::learn`: the GP fitted on the first 70 % of a recorded flight, scored on the rest.

#![allow(clippy::unwrap_used)]

use cloudpilot_core::flight::Flight;
use cloudpilot_core::model::effects::ModelVersion;
use cloudpilot_core::model::evaluate::OpenLoopSettings;
use cloudpilot_core::model::evaluate::open_loop_position_rmse;
use cloudpilot_core::model::gp::training::ResidualGpSettings;
use cloudpilot_core::model::learn::{
    AdoptedModel, LearnError, LearnOutcome, MODEL_DT_SECS, TRAIN_FRACTION, learn,
};
use cloudpilot_core::model::nominal::NominalParams;
use cloudpilot_core::physics::{EffectName, EffectSet};
use cloudpilot_core::sim::plant::{PlantSettings, record_excitation_flight};

fn drag_flight(secs: f64) -> Flight {
    let plant = PlantSettings::with_effects(EffectSet::realistic(EffectName::QuadraticDrag));
    record_excitation_flight(&plant, secs, 100.0, 10.0, 0.6, 5).unwrap()
}

#[test]
fn the_gp_learns_what_the_base_misses_on_the_held_out_part() {
    let flight = drag_flight(90.0);
    let base = ModelVersion::nominal_only(NominalParams::default());
    let settings = ResidualGpSettings {
        inducing: 20,
        ..ResidualGpSettings::default()
    };
    // A clock that advances 0.25 s per read: the fit is timed by exactly one read pair.
    let mut t = 0.0;
    let mut clock = || {
        t += 0.25;
        t
    };
    let LearnOutcome { report, spec, .. } = learn(&flight, &base, &settings, &mut clock).unwrap();
    assert_eq!(report.fit_secs, 0.25);
    assert!(
        report.gp.pos_rmse_2s < 0.7 * report.nominal.pos_rmse_2s,
        "{report:?}"
    );
    assert!(report.gp.vel_rmse < report.nominal.vel_rmse, "{report:?}");
    // The report's base metric is the base model's on the held-out 30 %, computed
    // independently here.
    let series = flight.resampled(MODEL_DT_SECS).unwrap();
    let (_, test) = series.split_at_fraction(TRAIN_FRACTION);
    let nominal = base.build(MODEL_DT_SECS).unwrap();
    let expected = open_loop_position_rmse(&nominal, &test, &OpenLoopSettings::default());
    assert_eq!(Some(report.nominal.pos_rmse_2s), expected);
    // The learned model is the saved one.
    assert_eq!(spec.dt_secs, MODEL_DT_SECS);
    assert_eq!(spec.nominal, base.nominal);
    let json = serde_json::to_value(report).unwrap();
    let mut keys: Vec<&str> = json
        .as_object()
        .unwrap()
        .keys()
        .map(String::as_str)
        .collect();
    keys.sort_unstable();
    assert_eq!(keys, ["fit_secs", "gp", "hyperparameters", "nominal"]);
    assert_eq!(
        json["hyperparameters"].as_object().unwrap().len(),
        4,
        "{json}"
    );
    assert!(json["nominal"]["pos_rmse_2s"].is_f64() && json["gp"]["vel_rmse"].is_f64());
}

#[test]
fn a_flight_too_short_to_hold_out_a_window_is_an_error() {
    // 5 s: 35 training samples at the model step, 15 held out (a window needs 21).
    let flight = drag_flight(5.0);
    let base = ModelVersion::nominal_only(NominalParams::default());
    let settings = ResidualGpSettings {
        inducing: 10,
        ..ResidualGpSettings::default()
    };
    let err = learn(&flight, &base, &settings, &mut || 0.0).unwrap_err();
    assert!(
        matches!(err, LearnError::HeldOutTooShort { samples, .. } if samples < 21),
        "{err}"
    );
    assert!(
        err.to_string()
            .contains("shorter than one 2 s open-loop window"),
        "{err}"
    );
}

#[test]
fn the_gp_is_adopted_where_it_helps_and_refused_on_a_clean_flight() {
    let settings = ResidualGpSettings {
        inducing: 20,
        ..ResidualGpSettings::default()
    };
    let base = ModelVersion::nominal_only(NominalParams::default());
    let helps = learn(&drag_flight(90.0), &base, &settings, &mut || 0.0).unwrap();
    assert_eq!(helps.adopted, AdoptedModel::Gp, "{:?}", helps.adoption);
    let a = &helps.adoption;
    assert!(a.p_value < 0.05 && a.windows >= 40, "{a:?}");
    // Every window is equally long, so the mean window loss is the squared 2 s RMSE.
    let r = &helps.report;
    let want = 1.0 - (r.gp.pos_rmse_2s / r.nominal.pos_rmse_2s).powi(2);
    assert!((a.gain - want).abs() < 1e-9, "{} vs {want}", a.gain);
    assert!(helps.adopted_spec().gp.is_some());
    let json = serde_json::to_value(&helps).unwrap();
    assert_eq!(json["adopted"], "gp");
    assert_eq!(json["adoption"]["adopted"], "gp");
    assert!(json["adoption"]["reason"].is_string() && json["nominal"]["pos_rmse_2s"].is_f64());

    // The nominal model is the truth here: whatever the GP fits is noise.
    let clean = PlantSettings::with_effects(EffectSet::none());
    let flight = record_excitation_flight(&clean, 90.0, 100.0, 10.0, 0.6, 5).unwrap();
    let refused = learn(&flight, &base, &settings, &mut || 0.0).unwrap();
    assert_eq!(
        refused.adopted,
        AdoptedModel::Nominal,
        "{:?}",
        refused.adoption
    );
    assert!(refused.adopted_spec().gp.is_none());
    assert_eq!(
        serde_json::to_value(&refused).unwrap()["adopted"],
        "nominal"
    );
}
