//! The thesis's Experiments 1 and 2 as reports: a table beside the thesis's numbers,
//! JSON, and figures (desired vs flown paths, errors over time), from the outcomes of
//! [`super::thesis::exp1`] / [`super::thesis::exp2`] over one or more seeds.
//!
//! Every setting a header names is read from what was flown (each flight's
//! [`FlightSpec`]: trajectory, duration, links, RMSE window) or from the
//! [`ThesisSettings`] the experiment ran with (MPC, compensation, hidden effects), and the
//! flight count is the flights the seeds actually flew. Headers describe the first
//! seed's flights: the seeds differ only in the links' and the noise's random draws.

use std::fmt::Write as _;

use serde_json::{Value, json};

use super::separation::separation_errors;
use super::thesis::{Exp1Outcome, Exp2Outcome, THESIS_TABLE_5_1, ThesisSettings};
use super::{EXP2_SPACING_M, Exp2Result, ExperimentError, FlightResult, FlightSpec, Rmse};
use crate::figure::{Figure, Mark, Series};
use crate::physics::EffectSet;
use crate::sim::network::LinkSettings;

/// Flights one seed of Experiment 1 flies: the GP's training flight and cases (a)–(c).
pub const EXP1_FLIGHTS_PER_SEED: usize = 4;

/// Figures sample the 100 Hz flights every this many ticks (20 Hz).
const PLOT_EVERY: usize = 5;

/// Case labels of Experiment 1, in the order of [`THESIS_TABLE_5_1`].
const EXP1_CASES: [(&str, &str); 3] = [
    ("a", "(a) no compensation"),
    ("b", "(b) compensation, nominal"),
    ("c", "(c) compensation, GP"),
];

/// `x_rmse`, `y_rmse`, `xy_rmse` as JSON.
fn rmse_json(r: &Rmse) -> Value {
    json!({"x_rmse": r.x_rmse, "y_rmse": r.y_rmse, "xy_rmse": r.xy_rmse})
}

/// The component-wise mean.
fn mean_rmse(rs: impl ExactSizeIterator<Item = Rmse>) -> Rmse {
    let n = rs.len().max(1) as f64;
    let (x, y, xy) = rs.fold((0.0, 0.0, 0.0), |(x, y, xy), r| {
        (x + r.x_rmse, y + r.y_rmse, xy + r.xy_rmse)
    });
    Rmse {
        x_rmse: x / n,
        y_rmse: y / n,
        xy_rmse: xy / n,
    }
}

/// The hidden effects' names, comma-separated (`none` if there are none).
pub fn effects_label(e: &EffectSet) -> String {
    let names: Vec<&str> = e.enabled().iter().map(|n| n.as_str()).collect();
    if names.is_empty() {
        "none".to_string()
    } else {
        names.join(",")
    }
}

/// A link's delay distribution and faults in words, e.g. `N(0.5, 0.1) s`.
pub fn describe_link(l: &LinkSettings) -> String {
    let mut s = format!("N({}, {}) s", l.delay_mean_secs, l.delay_std_secs);
    if l.jitter_secs > 0.0 {
        let _ = write!(s, " + U[0, {}) s jitter", l.jitter_secs);
    }
    if l.min_delay_secs > 0.0 {
        let _ = write!(s, ", at least {} s", l.min_delay_secs);
    }
    if l.loss_probability > 0.0 {
        let _ = write!(s, ", {} % loss", 100.0 * l.loss_probability);
    }
    if !l.outages.is_empty() {
        let _ = write!(s, ", {} outages", l.outages.len());
    }
    s
}

/// Both links of a flight in words: `τu, τd ~ …` when they are the same.
fn describe_links(spec: &FlightSpec) -> String {
    if spec.uplink == spec.downlink {
        format!("τu, τd ~ {}", describe_link(&spec.uplink))
    } else {
        format!(
            "τu ~ {}, τd ~ {}",
            describe_link(&spec.uplink),
            describe_link(&spec.downlink)
        )
    }
}

fn window_note(spec: &FlightSpec) -> String {
    format!(
        "RMSE window: true position vs the trajectory at every {:.0} Hz UAV tick from t = {:.0} s to {:.0} s \
         (the first {:.0} s — clock sync, first horizons, transient — are left out).",
        spec.client.inner_loop_hz, spec.rmse_from_secs, spec.duration_secs, spec.rmse_from_secs
    )
}

fn mpc_note(settings: &ThesisSettings) -> String {
    format!(
        "MPC H = {}, dt = {} s",
        settings.mpc.horizon_steps, settings.mpc.dt_secs
    )
}

/// `|p − p_d|` over time.
fn tracking_error(f: &FlightResult) -> Vec<(f64, f64)> {
    f.samples
        .iter()
        .step_by(PLOT_EVERY)
        .map(|s| {
            let (dx, dy) = (s.state[0] - s.desired[0], s.state[1] - s.desired[1]);
            (s.t_secs, dx.hypot(dy))
        })
        .collect()
}

/// The desired path (reference) and each flight's flown path from the RMSE window on.
fn path_series(flights: &[(&str, &FlightResult)]) -> Vec<Series> {
    let mut series = Vec::new();
    for (i, (label, f)) in flights.iter().enumerate() {
        let from = f.spec.rmse_from_secs;
        let shown = || f.samples.iter().filter(move |s| s.t_secs >= from);
        let name = if flights.len() == 1 {
            "desired".to_string()
        } else {
            format!("desired, {label}")
        };
        // One desired path when the flights share it.
        if i == 0 || f.spec.trajectory != flights[0].1.spec.trajectory {
            series.push(Series::new(
                name,
                Mark::Reference,
                shown().map(|s| (s.desired[0], s.desired[1])).collect(),
            ));
        }
        series.push(Series::new(
            *label,
            Mark::Line,
            shown().map(|s| (s.state[0], s.state[1])).collect(),
        ));
    }
    series
}

fn path_figure(name: String, title: String, flights: &[(&str, &FlightResult)]) -> Figure {
    Figure {
        name,
        title,
        x_label: "x [m]".to_string(),
        y_label: "y [m]".to_string(),
        equal_aspect: true,
        series: path_series(flights),
    }
}

/// One outcome per seed, at least one.
#[derive(Debug)]
struct Seeded<'a, O>(&'a [(u64, O)]);

impl<O> Clone for Seeded<'_, O> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<O> Copy for Seeded<'_, O> {}

impl<'a, O> Seeded<'a, O> {
    fn new(outcomes: &'a [(u64, O)]) -> Result<Self, ExperimentError> {
        if outcomes.is_empty() {
            return Err(ExperimentError::Spec("a report needs at least one seed"));
        }
        Ok(Self(outcomes))
    }

    fn seeds(&self) -> Vec<u64> {
        self.0.iter().map(|(s, _)| *s).collect()
    }

    /// The first seed's, which the headers and figures show.
    fn first(&self) -> &'a (u64, O) {
        &self.0[0]
    }

    /// Sets `v["per_seed"]` to one `entry` per seed when there is more than one.
    fn add_per_seed(&self, v: &mut Value, entry: impl Fn(u64, &O) -> Value) {
        if self.0.len() > 1 {
            v["per_seed"] = self.0.iter().map(|(seed, o)| entry(*seed, o)).collect();
        }
    }
}

/// Experiment 1 over one or more seeds.
#[derive(Debug, Clone, Copy)]
pub struct Exp1Report<'a> {
    settings: &'a ThesisSettings,
    outcomes: Seeded<'a, Exp1Outcome>,
    means: [Rmse; 3],
}

impl<'a> Exp1Report<'a> {
    /// The report of `outcomes` (seed, outcome), run with `settings`. Errors if there
    /// are none.
    pub fn new(
        settings: &'a ThesisSettings,
        outcomes: &'a [(u64, Exp1Outcome)],
    ) -> Result<Self, ExperimentError> {
        let seeded = Seeded::new(outcomes)?;
        let case = |f: fn(&Exp1Outcome) -> &FlightResult| {
            mean_rmse(outcomes.iter().map(|(_, o)| f(o).rmse))
        };
        Ok(Self {
            settings,
            outcomes: seeded,
            means: [case(|o| &o.a), case(|o| &o.b), case(|o| &o.c)],
        })
    }

    /// Mean RMSE of cases (a), (b), (c) over the seeds.
    pub fn means(&self) -> [Rmse; 3] {
        self.means
    }

    /// Flights flown, the GP's training flights included.
    pub fn flights(&self) -> usize {
        EXP1_FLIGHTS_PER_SEED * self.outcomes.0.len()
    }

    /// The lines above the table: what was flown, with what, over which seeds.
    pub fn header(&self) -> String {
        let spec = &self.outcomes.first().1.a.spec;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Experiment 1 — {}, {} s; {}; {}",
            spec.trajectory,
            spec.duration_secs,
            describe_links(spec),
            mpc_note(self.settings)
        );
        let _ = writeln!(
            s,
            "hidden effects: {}; compensation {:?}; GP trained on a previous flight (case (b) setting, seed + {})",
            effects_label(&self.settings.effects),
            self.settings.compensation,
            self.settings.training_seed_offset
        );
        let _ = writeln!(s, "seeds: {:?} (mean)", self.outcomes.seeds());
        s
    }

    /// The header, the table beside the thesis's Table 5.1 and its notes.
    pub fn text(&self) -> String {
        let mut s = self.header();
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "{:<28} {:>9} {:>9} {:>9}   {:>9} {:>9} {:>9}",
            "case", "X-RMSE", "Y-RMSE", "XY-RMSE", "thesis X", "thesis Y", "thesis XY"
        );
        for ((m, (_, t)), (_, name)) in self.means.iter().zip(&THESIS_TABLE_5_1).zip(EXP1_CASES) {
            let _ = writeln!(
                s,
                "{:<28} {:>9.4} {:>9.4} {:>9.4}   {:>9.4} {:>9.4} {:>9.4}",
                name, m.x_rmse, m.y_rmse, m.xy_rmse, t.x_rmse, t.y_rmse, t.xy_rmse
            );
        }
        let _ = writeln!(s, "(m) {}", window_note(&self.outcomes.first().1.a.spec));
        let _ = writeln!(
            s,
            "(c)/(a) XY = {:.3} (thesis {:.3}); {} flights",
            self.means[2].xy_rmse / self.means[0].xy_rmse,
            THESIS_TABLE_5_1[2].1.xy_rmse / THESIS_TABLE_5_1[0].1.xy_rmse,
            self.flights()
        );
        s
    }

    /// `{"a", "b", "c": {x_rmse, y_rmse, xy_rmse}, "hidden_effects", "seeds"}`, and
    /// `"per_seed"` with more than one seed.
    pub fn json(&self) -> Value {
        let [a, b, c] = &self.means;
        let mut v = json!({
            "a": rmse_json(a),
            "b": rmse_json(b),
            "c": rmse_json(c),
            "hidden_effects": effects_label(&self.settings.effects),
            "seeds": self.outcomes.seeds(),
        });
        self.outcomes
            .add_per_seed(&mut v, |seed, o| json!({"seed": seed, "a": rmse_json(&o.a.rmse), "b": rmse_json(&o.b.rmse), "c": rmse_json(&o.c.rmse)}));
        v
    }

    /// The first seed's figures: each case's desired vs flown path (`exp1_path_a` …)
    /// and the three tracking errors over time (`exp1_error`).
    pub fn figures(&self) -> Vec<Figure> {
        let (seed, o) = self.outcomes.first();
        let cases = [&o.a, &o.b, &o.c];
        let mut out: Vec<Figure> = cases
            .iter()
            .zip(EXP1_CASES)
            .map(|(f, (key, label))| {
                path_figure(
                    format!("exp1_path_{key}"),
                    format!(
                        "Experiment 1 {label}, seed {seed}: desired vs flown (t ≥ {:.0} s)",
                        f.spec.rmse_from_secs
                    ),
                    &[(label, f)],
                )
            })
            .collect();
        out.push(Figure {
            name: "exp1_error".to_string(),
            title: format!("Experiment 1, seed {seed}: XY tracking error"),
            x_label: "t [s]".to_string(),
            y_label: "|p − p_d| [m]".to_string(),
            equal_aspect: false,
            series: cases
                .iter()
                .zip(EXP1_CASES)
                .map(|(f, (_, label))| Series::new(label, Mark::Line, tracking_error(f)))
                .collect(),
        });
        out
    }
}

/// Experiment 2 over one or more seeds.
#[derive(Debug, Clone)]
pub struct Exp2Report<'a> {
    settings: &'a ThesisSettings,
    outcomes: Seeded<'a, Exp2Outcome>,
    /// Mean separation RMSE and per-UAV RMSE: without, with.
    means: [(f64, Vec<Rmse>); 2],
}

impl<'a> Exp2Report<'a> {
    /// The report of `outcomes` (seed, outcome), run with `settings`. Errors if there
    /// are none or a run flew no UAV.
    pub fn new(
        settings: &'a ThesisSettings,
        outcomes: &'a [(u64, Exp2Outcome)],
    ) -> Result<Self, ExperimentError> {
        let seeded = Seeded::new(outcomes)?;
        let uavs = outcomes[0].1.without.uavs.len();
        let consistent = outcomes.iter().all(|(_, o)| {
            [&o.without, &o.with]
                .iter()
                .all(|r| r.uavs.len() == uavs && r.flights.len() == uavs)
        });
        if uavs == 0 || !consistent {
            return Err(ExperimentError::Spec(
                "every run of a report flies the same UAVs",
            ));
        }
        let summary = |f: fn(&Exp2Outcome) -> &Exp2Result| {
            let n = outcomes.len() as f64;
            let sep = outcomes
                .iter()
                .map(|(_, o)| f(o).separation_rmse)
                .sum::<f64>()
                / n;
            let per_uav = (0..uavs)
                .map(|i| mean_rmse(outcomes.iter().map(|(_, o)| f(o).uavs[i])))
                .collect();
            (sep, per_uav)
        };
        Ok(Self {
            settings,
            outcomes: seeded,
            means: [summary(|o| &o.without), summary(|o| &o.with)],
        })
    }

    /// Mean separation RMSE without and with compensation, m.
    pub fn separation_rmse(&self) -> [f64; 2] {
        [self.means[0].0, self.means[1].0]
    }

    /// Flights flown: per seed, the GP's training flight and every UAV's flight with
    /// and without compensation.
    pub fn flights(&self) -> usize {
        self.outcomes
            .0
            .iter()
            .map(|(_, o)| 1 + o.without.flights.len() + o.with.flights.len())
            .sum()
    }

    /// The lines above the table: what was flown, with what, over which seeds.
    pub fn header(&self) -> String {
        let flights = &self.outcomes.first().1.without.flights;
        let mut s = String::new();
        let duration = flights.first().map_or(0.0, |f| f.spec.duration_secs);
        let _ = writeln!(
            s,
            "Experiment 2 — {} UAVs, {duration} s, nominal spacing {EXP2_SPACING_M} m; {}",
            flights.len(),
            mpc_note(self.settings)
        );
        for (i, f) in flights.iter().enumerate() {
            let _ = writeln!(
                s,
                "  UAV {}: {}; {}",
                i + 1,
                f.spec.trajectory,
                describe_links(&f.spec)
            );
        }
        let _ = writeln!(
            s,
            "hidden effects: {}; seeds {:?} (mean)",
            effects_label(&self.settings.effects),
            self.outcomes.seeds()
        );
        s
    }

    /// The header, the table and its notes.
    pub fn text(&self) -> String {
        let mut s = self.header();
        let _ = writeln!(s);
        let uavs = self.means[0].1.len();
        let _ = write!(s, "{:<34}", "");
        for i in 0..uavs {
            let _ = write!(s, " {:>12}", format!("UAV {} XY", i + 1));
        }
        let _ = writeln!(s, " {:>16}", "separation RMSE");
        let rows = [
            "without compensation (nominal)".to_string(),
            format!("with compensation ({:?}) + GP", self.settings.compensation),
        ];
        for (label, (sep, per_uav)) in rows.iter().zip(&self.means) {
            let _ = write!(s, "{label:<34}");
            for r in per_uav {
                let _ = write!(s, " {:>12.4}", r.xy_rmse);
            }
            let _ = writeln!(s, " {sep:>16.4}");
        }
        let [without, with] = self.separation_rmse();
        let _ = writeln!(
            s,
            "(m) separation error = | |p1 − p2| − {EXP2_SPACING_M} m |, same window; with/without = {:.3}; {} flights",
            with / without,
            self.flights()
        );
        if let Some(f) = self.outcomes.first().1.without.flights.first() {
            let _ = writeln!(s, "{}", window_note(&f.spec));
        }
        s
    }

    /// `{"without", "with": {separation_rmse, uavs}, "hidden_effects", "seeds"}`, and
    /// `"per_seed"` with more than one seed.
    pub fn json(&self) -> Value {
        let part = |(sep, uavs): &(f64, Vec<Rmse>)| json!({"separation_rmse": sep, "uavs": uavs.iter().map(rmse_json).collect::<Vec<_>>()});
        let mut v = json!({
            "without": part(&self.means[0]),
            "with": part(&self.means[1]),
            "hidden_effects": effects_label(&self.settings.effects),
            "seeds": self.outcomes.seeds(),
        });
        self.outcomes.add_per_seed(
            &mut v,
            |seed, o| json!({"seed": seed, "without": o.without, "with": o.with}),
        );
        v
    }

    /// The first seed's figures: both UAVs' desired vs flown paths without and with
    /// compensation (`exp2_path_without`, `exp2_path_with`) and the separation error
    /// over time (`exp2_separation`).
    pub fn figures(&self) -> Vec<Figure> {
        let (seed, o) = self.outcomes.first();
        let runs = [
            ("without", "without compensation", &o.without),
            ("with", "with compensation + GP", &o.with),
        ];
        let mut out = Vec::new();
        let mut separation = Vec::new();
        for (key, label, r) in runs {
            let names: Vec<String> = (1..=r.flights.len()).map(|i| format!("UAV {i}")).collect();
            let flights: Vec<(&str, &FlightResult)> =
                names.iter().map(String::as_str).zip(&r.flights).collect();
            let from = r.flights.first().map_or(0.0, |f| f.spec.rmse_from_secs);
            out.push(path_figure(
                format!("exp2_path_{key}"),
                format!("Experiment 2 {label}, seed {seed} (t ≥ {from:.0} s)"),
                &flights,
            ));
            if let [a, b] = r.flights.as_slice() {
                let errors = separation_errors(&a.samples, &b.samples, EXP2_SPACING_M);
                separation.push(Series::new(
                    label,
                    Mark::Line,
                    errors.into_iter().step_by(PLOT_EVERY).collect(),
                ));
            }
        }
        out.push(Figure {
            name: "exp2_separation".to_string(),
            title: format!("Experiment 2, seed {seed}: separation error"),
            x_label: "t [s]".to_string(),
            y_label: format!("| |p1 − p2| − {EXP2_SPACING_M} | [m]"),
            equal_aspect: false,
            series: separation,
        });
        out
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use super::*;
    use crate::model::nominal::{NominalModel, NominalParams};
    use crate::ncs::CompensationMode;
    use crate::ncs::planner::FeedbackPlanner;
    use crate::sim::experiment::thesis::TrainingReport;
    use crate::sim::experiment::{exp2_specs, fly};
    use crate::sim::plant::PlantSettings;
    use crate::trajectory::Trajectory;

    /// A short real flight of `spec` (2 s, window from 1 s) with the feedback planner.
    fn flown(mut spec: FlightSpec) -> FlightResult {
        spec.duration_secs = 2.0;
        spec.rmse_from_secs = 1.0;
        let p = NominalParams::default();
        fly(
            &spec,
            p,
            Arc::new(NominalModel::new(p, 0.1).unwrap()),
            Box::new(FeedbackPlanner::default()),
        )
        .unwrap()
    }

    fn thesis_spec(seed: u64) -> FlightSpec {
        FlightSpec::thesis(CompensationMode::Thesis, PlantSettings::default(), seed)
    }

    fn exp1_outcome(spec: &FlightSpec) -> Exp1Outcome {
        let f = flown(spec.clone());
        Exp1Outcome {
            a: f.clone(),
            b: flown(FlightSpec {
                seed: spec.seed + 1,
                ..spec.clone()
            }),
            c: f.clone(),
            training: TrainingReport {
                seed: spec.seed + 1000,
                pairs: 10,
                flight_rmse: f.rmse,
            },
        }
    }

    #[test]
    fn exp1_header_is_read_from_what_was_flown() {
        let settings = ThesisSettings::default();
        let outcomes = vec![
            (1, exp1_outcome(&thesis_spec(1))),
            (2, exp1_outcome(&thesis_spec(2))),
        ];
        let report = Exp1Report::new(&settings, &outcomes).unwrap();
        let text = report.text();
        for part in [
            "Experiment 1 — circle r = 0.5 m, T = 10 s about (0, 0), 2 s; τu, τd ~ N(0.5, 0.1) s; MPC H = 20, dt = 0.1 s",
            "hidden effects: time_constant,linear_drag; compensation Thesis",
            "seeds: [1, 2] (mean)",
            "; 8 flights",
            "from t = 1 s to 2 s",
        ] {
            assert!(text.contains(part), "{part} missing from\n{text}");
        }
        // Other settings, other header.
        let mut spec = thesis_spec(3);
        spec.trajectory = Trajectory::Circle {
            center_x_m: 0.0,
            center_y_m: 0.0,
            radius_m: 0.8,
            period_secs: 16.0,
            phase_rad: 0.0,
        };
        spec.uplink = LinkSettings::normal(0.2, 0.05);
        let mut settings = ThesisSettings::default();
        settings.mpc.horizon_steps = 15;
        let outcomes = vec![(3, exp1_outcome(&spec))];
        let text = Exp1Report::new(&settings, &outcomes).unwrap().header();
        for part in [
            "circle r = 0.8 m, T = 16 s",
            "τu ~ N(0.2, 0.05) s, τd ~ N(0.5, 0.1) s",
            "MPC H = 15",
            "seeds: [3] (mean)",
        ] {
            assert!(text.contains(part), "{part} missing from\n{text}");
        }
        assert!(Exp1Report::new(&settings, &[]).is_err());
    }

    #[test]
    fn exp1_means_json_and_figures() {
        let settings = ThesisSettings::default();
        let outcomes = vec![
            (1, exp1_outcome(&thesis_spec(1))),
            (2, exp1_outcome(&thesis_spec(2))),
        ];
        let report = Exp1Report::new(&settings, &outcomes).unwrap();
        let b = [&outcomes[0].1.b.rmse, &outcomes[1].1.b.rmse];
        assert_eq!(report.means()[1].x_rmse, (b[0].x_rmse + b[1].x_rmse) / 2.0);
        let json = report.json();
        assert_eq!(json["b"]["xy_rmse"], (b[0].xy_rmse + b[1].xy_rmse) / 2.0);
        assert_eq!(json["seeds"], json!([1, 2]));
        assert_eq!(json["per_seed"][1]["b"]["y_rmse"], b[1].y_rmse);
        assert_eq!(json["hidden_effects"], "time_constant,linear_drag");
        // One seed: no per-seed breakdown.
        let one = Exp1Report::new(&settings, &outcomes[..1]).unwrap();
        assert!(one.json().get("per_seed").is_none());

        let figs = report.figures();
        let names: Vec<&str> = figs.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            ["exp1_path_a", "exp1_path_b", "exp1_path_c", "exp1_error"]
        );
        let a = &outcomes[0].1.a;
        let in_window = a.samples.iter().filter(|s| s.t_secs >= 1.0).count();
        let path = &figs[0];
        assert!(path.equal_aspect);
        assert_eq!(path.series.len(), 2);
        assert_eq!(path.series[0].mark, Mark::Reference);
        assert_eq!(path.series[1].points.len(), in_window);
        let last = a.samples.last().unwrap();
        assert_eq!(
            path.series[1].points.last(),
            Some(&(last.state[0], last.state[1]))
        );
        let error = &figs[3];
        assert_eq!(error.series.len(), 3);
        assert_eq!(
            error.series[0].points.len(),
            a.samples.len().div_ceil(PLOT_EVERY)
        );
        let s = &a.samples[PLOT_EVERY];
        let e = (s.state[0] - s.desired[0]).hypot(s.state[1] - s.desired[1]);
        assert_eq!(error.series[0].points[1], (s.t_secs, e));
    }

    fn exp2_result(seed: u64) -> Exp2Result {
        let flights: Vec<FlightResult> =
            exp2_specs(CompensationMode::Thesis, PlantSettings::default(), seed)
                .into_iter()
                .map(flown)
                .collect();
        Exp2Result {
            uavs: flights.iter().map(|f| f.rmse).collect(),
            separation_rmse: 0.1 * seed as f64,
            flights,
        }
    }

    #[test]
    fn exp2_header_table_json_and_figures() {
        let settings = ThesisSettings::default();
        let outcomes: Vec<(u64, Exp2Outcome)> = (1..=2)
            .map(|seed| {
                let o = Exp2Outcome {
                    without: exp2_result(seed),
                    with: exp2_result(seed + 2),
                };
                (seed, o)
            })
            .collect();
        let report = Exp2Report::new(&settings, &outcomes).unwrap();
        assert_eq!(report.flights(), 10);
        let [without, with] = report.separation_rmse();
        assert!((without - 0.15).abs() < 1e-12 && (with - 0.35).abs() < 1e-12);
        let text = report.text();
        for part in [
            "Experiment 2 — 2 UAVs, 2 s, nominal spacing 0.5 m; MPC H = 20, dt = 0.1 s",
            "UAV 1: circle r = 0.5 m, T = 10 s about (0, 0); τu, τd ~ N(0.5, 0.1) s",
            "UAV 2: circle r = 0.5 m, T = 10 s about (0.5, 0); τu, τd ~ N(0.3, 0.05) s",
            "seeds [1, 2] (mean)",
            "UAV 1 XY",
            "UAV 2 XY",
            "with compensation (Thesis) + GP",
            "with/without = 2.333; 10 flights",
        ] {
            assert!(text.contains(part), "{part} missing from\n{text}");
        }
        let json = report.json();
        assert_eq!(json["with"]["separation_rmse"], with);
        assert_eq!(json["without"]["uavs"].as_array().unwrap().len(), 2);
        assert_eq!(json["per_seed"][0]["with"]["separation_rmse"], 0.1 * 3.0);

        let figs = report.figures();
        let names: Vec<&str> = figs.iter().map(|f| f.name.as_str()).collect();
        assert_eq!(
            names,
            ["exp2_path_without", "exp2_path_with", "exp2_separation"]
        );
        // Desired and flown for each UAV (their circles differ).
        let marks: Vec<Mark> = figs[0].series.iter().map(|s| s.mark).collect();
        assert_eq!(
            marks,
            [Mark::Reference, Mark::Line, Mark::Reference, Mark::Line]
        );
        // The separation figure is the one pairing, every fifth sample.
        let r = &outcomes[0].1.without;
        let errors = separation_errors(&r.flights[0].samples, &r.flights[1].samples, 0.5);
        let sep = &figs[2].series[0];
        assert_eq!(sep.points.len(), errors.len().div_ceil(PLOT_EVERY));
        assert_eq!(sep.points[2], errors[2 * PLOT_EVERY]);
        assert_eq!(figs[2].series.len(), 2);
    }
}
