//! The CLI spec of an [`EffectSet`]: `name=value[:value],...`, e.g.
//! `quadratic_drag=0.8,constant_wind=0.05:-0.03,time_constant=0.4:0.35,input_delay=0.08`.
//!
//! The values are the effect's parameters in table order ([`super::effect::EffectSpec`]).
//! A bare name (`linear_drag`) means that effect at its realistic magnitude; the empty
//! string and `none` mean no effects. Display writes the same format in canonical order
//! (`none` for the empty set), and parses back to an equal set.

use std::fmt;
use std::str::FromStr;

use super::effect::Effect;
use super::error::EffectsError;
use super::name::EffectName;
use super::set::EffectSet;

impl fmt::Display for EffectSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_empty() {
            return f.write_str("none");
        }
        for (i, effect) in self.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            write!(f, "{}=", effect.name())?;
            for (j, v) in effect.params().iter().enumerate() {
                if j > 0 {
                    f.write_str(":")?;
                }
                write!(f, "{v}")?;
            }
        }
        Ok(())
    }
}

impl FromStr for EffectSet {
    type Err = EffectsError;

    fn from_str(spec: &str) -> Result<Self, Self::Err> {
        let spec = spec.trim();
        let mut effects = EffectSet::none();
        if spec.is_empty() || spec == "none" {
            return Ok(effects);
        }
        for item in spec.split(',').map(str::trim) {
            let (name_text, value_text) = match item.split_once('=') {
                Some((n, v)) => (n.trim(), Some(v.trim())),
                None => (item, None),
            };
            let name: EffectName = name_text.parse()?;
            if effects.contains(name) {
                return Err(EffectsError::Duplicate(name));
            }
            let effect = match value_text {
                None => Effect::realistic(name),
                Some(text) => {
                    let parts: Vec<&str> = text.split(':').map(str::trim).collect();
                    if parts.len() != name.arity() {
                        return Err(EffectsError::WrongArity {
                            effect: name,
                            expected: name.arity(),
                            found: parts.len(),
                            text: text.to_string(),
                        });
                    }
                    let values = parts
                        .iter()
                        .map(|p| {
                            p.parse::<f64>().map_err(|_| EffectsError::BadNumber {
                                effect: name,
                                text: (*p).to_string(),
                            })
                        })
                        .collect::<Result<Vec<f64>, _>>()?;
                    Effect::from_params(name, &values)
                }
            };
            effects = effects.with(effect);
        }
        effects.validate()?;
        Ok(effects)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::nominal::NominalParams;
    use crate::physics::name::UnknownEffect;

    #[test]
    fn names_round_trip_through_display_fromstr_and_serde() {
        let expected = [
            "time_constant",
            "linear_drag",
            "quadratic_drag",
            "constant_wind",
            "input_delay",
            "input_saturation",
            "axis_coupling",
            "loop_gain",
            "feedforward",
            "acceleration_limit",
        ];
        for (name, text) in EffectName::ALL.into_iter().zip(expected) {
            assert_eq!(name.to_string(), text);
            assert_eq!(text.parse::<EffectName>().unwrap(), name);
            assert_eq!(serde_json::to_string(&name).unwrap(), format!("\"{text}\""));
            assert_eq!(
                serde_json::from_str::<EffectName>(&format!("\"{text}\"")).unwrap(),
                name
            );
        }
        assert!("QuadraticDrag".parse::<EffectName>().is_err());
    }

    #[test]
    fn parses_the_cli_spec() {
        use EffectName as N;
        let e: EffectSet =
            "quadratic_drag=0.8,constant_wind=0.05:-0.03,time_constant=0.4:0.35,input_delay=0.08"
                .parse()
                .unwrap();
        assert_eq!(
            e.get(N::QuadraticDrag),
            Some(Effect::QuadraticDrag { c_per_m: 0.8 })
        );
        assert_eq!(
            e.get(N::ConstantWind),
            Some(Effect::ConstantWind {
                ax_mps2: 0.05,
                ay_mps2: -0.03
            })
        );
        assert_eq!(
            e.get(N::TimeConstant),
            Some(Effect::TimeConstant {
                tau_x_secs: 0.4,
                tau_y_secs: 0.35
            })
        );
        assert_eq!(
            e.get(N::InputDelay),
            Some(Effect::InputDelay { delay_secs: 0.08 })
        );
        assert_eq!(e.get(N::LinearDrag), None);
        assert_eq!(e.enabled().len(), 4);
        // Display is the same spec and parses back to the same value.
        assert_eq!(e.to_string().parse::<EffectSet>().unwrap(), e);
        assert_eq!(
            EffectSet::all_realistic()
                .to_string()
                .parse::<EffectSet>()
                .unwrap(),
            EffectSet::all_realistic()
        );
    }

    #[test]
    fn bare_name_means_realistic_and_empty_means_none() {
        let e: EffectSet = "linear_drag, axis_coupling".parse().unwrap();
        assert_eq!(
            e.get(EffectName::LinearDrag),
            Some(Effect::LinearDrag { c_per_sec: 0.4 })
        );
        assert_eq!(
            e.get(EffectName::AxisCoupling),
            Some(Effect::AxisCoupling { angle_rad: 0.15 })
        );
        assert_eq!("".parse::<EffectSet>().unwrap(), EffectSet::none());
        assert_eq!("none".parse::<EffectSet>().unwrap(), EffectSet::none());
        assert_eq!(EffectSet::none().to_string(), "none");
    }

    #[test]
    fn rejects_bad_specs_with_the_reason() {
        assert!(matches!(
            "quadratic_dreg=0.8".parse::<EffectSet>(),
            Err(EffectsError::UnknownEffect(UnknownEffect(n))) if n == "quadratic_dreg"
        ));
        assert!(matches!(
            "linear_drag=abc".parse::<EffectSet>(),
            Err(EffectsError::BadNumber { effect: EffectName::LinearDrag, text }) if text == "abc"
        ));
        assert!(matches!(
            "linear_drag=NaN".parse::<EffectSet>(),
            Err(EffectsError::InvalidValue {
                effect: EffectName::LinearDrag,
                ..
            })
        ));
        assert!(matches!(
            "input_delay=-0.1".parse::<EffectSet>(),
            Err(EffectsError::InvalidValue {
                field: "delay_secs",
                ..
            })
        ));
        assert!(matches!(
            "constant_wind=0.1".parse::<EffectSet>(),
            Err(EffectsError::WrongArity {
                expected: 2,
                found: 1,
                ..
            })
        ));
        assert!(matches!(
            "time_constant=0.3:0".parse::<EffectSet>(),
            Err(EffectsError::InvalidValue {
                field: "tau_y_secs",
                ..
            })
        ));
        assert!(matches!(
            "input_delay=0.1,input_delay=0.2".parse::<EffectSet>(),
            Err(EffectsError::Duplicate(EffectName::InputDelay))
        ));
        let msg = "foo=1".parse::<EffectSet>().unwrap_err().to_string();
        assert!(msg.contains("unknown effect `foo`"), "{msg}");
    }

    #[test]
    fn scaled_is_linear_in_strength() {
        use EffectName as N;
        let nominal = NominalParams::default();
        let e = EffectSet::all_realistic();
        let half = e.scaled(0.5, &nominal);
        assert_eq!(
            half.get(N::QuadraticDrag),
            Some(Effect::QuadraticDrag { c_per_m: 0.5 })
        );
        assert_eq!(
            half.get(N::InputDelay),
            Some(Effect::InputDelay { delay_secs: 0.04 })
        );
        assert!((half.time_constants(&nominal).tau_x_secs - 0.36).abs() < 1e-15);
        assert_eq!(
            half.get(N::InputSaturation),
            Some(Effect::InputSaturation { limit_mps: 0.8 })
        );
        assert_eq!(e.scaled(1.0, &nominal), e);
        let zero = e.scaled(0.0, &nominal);
        assert_eq!(zero.get(N::InputSaturation), None);
        assert_eq!(
            zero.get(N::LinearDrag),
            Some(Effect::LinearDrag { c_per_sec: 0.0 })
        );
    }
}
