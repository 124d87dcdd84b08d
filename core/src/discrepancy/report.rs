//! The discrepancy report as text for people (the JSON form is the report's serde
//! form).

use std::fmt::Write as _;

use super::DiscrepancyReport;
use crate::flight::UniformSeries;

/// The report for people: what was analysed (`source` names it), the verdict, the
/// held-out gap before and after with the noise floor, the diagnostics of both models
/// and the selection's rounds.
pub fn text(r: &DiscrepancyReport, flight: &UniformSeries, source: &str) -> String {
    let mut s = String::new();
    let fit_secs = flight.duration_secs() - r.holdout_secs;
    let _ = writeln!(
        s,
        "flight {}: {:.1} s at {:.0} Hz ({fit_secs:.1} s to find and fit, {:.1} s held out)",
        source,
        flight.duration_secs(),
        1.0 / flight.dt_secs(),
        r.holdout_secs
    );
    let _ = writeln!(s, "verdict: {}", r.summary);
    let (b, a) = (&r.gap_before_detail, &r.gap_after_detail);
    let _ = writeln!(
        s,
        "gap (held out, {:.1} s open loop, position RMSE): before {:.4} m (x {:.4}, y {:.4}) -> after {:.4} m (x {:.4}, y {:.4}): {:+.0} %",
        r.gap_horizon_secs,
        b.total_m,
        b.x_m,
        b.y_m,
        a.total_m,
        a.x_m,
        a.y_m,
        -100.0 * r.gap_reduction
    );
    let _ = writeln!(
        s,
        "noise floor ~ {:.4} m (sigma_v {:.1} mm/s, sigma_p {:.2} mm): {:.0} % of the remaining squared gap",
        r.noise_floor,
        1e3 * r.noise.sigma_velocity_mps,
        1e3 * r.noise.sigma_position_m,
        100.0 * r.noise_share
    );
    for (label, f) in [("before", &r.findings_before), ("after", &r.findings_after)] {
        let _ = writeln!(s, "-- {label} (fit part)");
        let o = &f.one_step_rmse;
        let _ = writeln!(
            s,
            "   one-step RMSE x {:.2e} m, y {:.2e} m, vx {:.2e} m/s, vy {:.2e} m/s; 0.1 s residual RMS vx {:.4}, vy {:.4} m/s",
            o[0], o[1], o[2], o[3], f.residual_rms[0], f.residual_rms[1]
        );
        let _ = writeln!(
            s,
            "   whiteness (Ljung-Box, {} lags): Q {:.0} / {:.0}, p {:.2e} / {:.2e}",
            f.ljung_box[0].lags,
            f.ljung_box[0].q,
            f.ljung_box[1].q,
            f.ljung_box[0].p_value,
            f.ljung_box[1].p_value
        );
        let corr: Vec<String> = f
            .correlations
            .iter()
            .map(|c| {
                format!(
                    "{} [{}] {:+.2}/{:+.2}",
                    c.regressor, c.effect, c.value[0], c.value[1]
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "   regressors (r_x/r_y; constant: t-stat): {}",
            corr.join(", ")
        );
        let _ = writeln!(
            s,
            "   lag scan peak: {:.2} s (r {:+.2})",
            f.lag.lag_secs, f.lag.correlation
        );
        let overall = f.residual_rms[0].hypot(f.residual_rms[1]).max(1e-12);
        let mut bins: Vec<_> = f.regimes.iter().filter(|b| b.count >= 5).collect();
        bins.sort_by(|x, y| (y.rms[0].hypot(y.rms[1])).total_cmp(&x.rms[0].hypot(x.rms[1])));
        let worst: Vec<String> = bins
            .iter()
            .take(4)
            .map(|b| {
                format!(
                    "{} {} (n {}, x{:.1})",
                    b.regime,
                    b.bin,
                    b.count,
                    b.rms[0].hypot(b.rms[1]) / overall
                )
            })
            .collect();
        let _ = writeln!(s, "   worst regimes (RMS / overall): {}", worst.join("; "));
    }
    match &r.unexplained {
        None => {
            let _ = writeln!(
                s,
                "unexplained: nothing (the residual depends on none of time, position, velocity, command)"
            );
        }
        Some(u) => {
            let on: Vec<String> = u
                .dependences
                .iter()
                .map(|d| {
                    let comp = if d.variable == super::unexplained::Variable::Time {
                        String::new()
                    } else {
                        format!("_{}", ["x", "y"][d.component])
                    };
                    format!(
                        "{}{comp} on v{} (eta2 {:.2}, p {:.1e})",
                        d.variable.as_str(),
                        ["x", "y"][d.axis],
                        d.eta2,
                        d.p_value
                    )
                })
                .collect();
            let _ = writeln!(
                s,
                "unexplained: depends on {}; gap {:.4} m = {:.1} x the noise floor (descriptive only: the floor is not trustworthy on real data)",
                on.join(", "),
                u.gap_m,
                u.over_noise
            );
        }
    }
    if let Some(d) = &r.drift {
        let _ = writeln!(
            s,
            "drift: {} changes during the flight at x {:+.5} m/s^3 (p {:.1e}), y {:+.5} m/s^3 (p {:.1e}), refitted over {} blocks",
            d.name,
            d.rate_mps3[0],
            d.p_value[0],
            d.rate_mps3[1],
            d.p_value[1],
            d.block_mid_secs.len()
        );
    }
    let _ = writeln!(
        s,
        "-- selection (BIC + min RSS reduction) proposes; adopted only past the out-of-fold gate (Diebold-Mariano, effect-size floor, held-out veto)"
    );
    for (i, round) in r.selection.rounds.iter().enumerate() {
        let top: Vec<String> = round
            .candidates
            .iter()
            .take(3)
            .map(|c| {
                format!(
                    "{} (rss {:.4}, -{:.0} %)",
                    c.name,
                    c.rss,
                    100.0 * (1.0 - c.rss / round.rss_before)
                )
            })
            .collect();
        let _ = writeln!(
            s,
            "   round {}: rss {:.4}; best {}; {}",
            i + 1,
            round.rss_before,
            top.join(", "),
            match round.accepted {
                Some(n) => format!("accepted {n}"),
                None => "stop".to_string(),
            }
        );
        if let Some(c) = &round.check {
            let _ = writeln!(
                s,
                "      gate: {} out-of-fold windows, p {:.1e}, gain {:+.0} %; held out {:.4} -> {:.4} m",
                c.out_of_fold.windows,
                c.out_of_fold.p_value,
                100.0 * c.gain,
                c.held_out_current_m,
                c.held_out_candidate_m
            );
        }
    }
    for c in &r.selection.rejected {
        let params: Vec<String> = c
            .effect
            .param_names()
            .iter()
            .zip(c.effect.params())
            .map(|(k, v)| format!("{k}={v:.4}"))
            .collect();
        let evidence = match (c.p_value, c.gain) {
            (Some(p), Some(g)) => format!("p {p:.1e}, out-of-fold gain {:+.0} %", 100.0 * g),
            _ => format!("fit-part RSS {:+.1} %", -100.0 * c.rss_reduction),
        };
        let with = c
            .with
            .map_or(String::new(), |w| format!(" together with {w}"));
        let _ = writeln!(
            s,
            "   rejected: {} ({}){with}: {} ({evidence})",
            c.name,
            params.join(", "),
            c.reason.describe()
        );
    }
    if !r.selection.pruned.is_empty() {
        let pruned: Vec<String> = r.selection.pruned.iter().map(|n| n.to_string()).collect();
        let _ = writeln!(s, "   pruned: {}", pruned.join(", "));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discrepancy::{DiscrepancySettings, analyse};
    use crate::model::State;
    use crate::model::effects::ModelVersion;
    use crate::model::nominal::NominalParams;
    use crate::physics::{EffectName, EffectSet};
    use crate::sim::plant::{PlantSettings, excitation_commands, record_flight};

    #[test]
    fn json_report_has_the_documented_keys_and_text_names_the_effect() {
        let excitation = excitation_commands(9, 40.0, 0.6);
        let flight = record_flight(
            &PlantSettings::with_effects(EffectSet::realistic(EffectName::InputSaturation)),
            &State::zeros(),
            &mut |t, x| excitation.command(t, x),
            40.0,
            100.0,
            9,
        )
        .unwrap();
        let start = ModelVersion::new(NominalParams::default(), EffectSet::none(), "nominal");
        let measured = UniformSeries::from_flight(&flight).unwrap();
        let report = analyse(&measured, &start, &DiscrepancySettings::default()).unwrap();
        let json: serde_json::Value = serde_json::to_value(&report).unwrap();
        assert_eq!(json["effects"][0]["name"], "input_saturation");
        assert!(json["effects"][0]["params"]["limit_mps"].as_f64().unwrap() > 0.3);
        assert!(json["gap_before"].as_f64().unwrap() > json["gap_after"].as_f64().unwrap());
        assert_eq!(json["verdict"], "effects_named");
        let text = text(&report, &measured, "f.csv");
        assert!(
            text.contains("verdict: named: input_saturation (limit_mps="),
            "{text}"
        );
        // Every part of the report is there: the source, the gap, both diagnostics,
        // the selection.
        for part in [
            "flight f.csv: 40.0 s at 100 Hz",
            "gap (held out, 2.0 s open loop",
            "-- before (fit part)",
            "-- after (fit part)",
            "-- selection (BIC + min RSS reduction)",
            "accepted input_saturation",
        ] {
            assert!(text.contains(part), "{part} missing from\n{text}");
        }
    }
}
