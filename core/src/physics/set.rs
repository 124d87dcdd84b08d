//! [`EffectSet`]: a set of effects with their parameters, at most one of each name,
//! held in canonical ([`EffectName::ALL`]) order. The one representation the truth plant,
//! the model versions and the discrepancy workflow share.

use std::fmt;
use std::ops::Deref;

use serde::{Deserialize, Serialize};

use super::effect::Effect;
use super::error::EffectsError;
use super::name::EffectName;
use crate::model::nominal::NominalParams;

/// Fills the unused tail of an [`EffectSet`]; never visible.
const UNUSED: Effect = Effect::LinearDrag { c_per_sec: 0.0 };

/// A set of effects, at most one per [`EffectName`], in canonical order. Derefs to the
/// slice of its effects. `Default` is the empty set (the nominal model).
///
/// Serialises as the list of its effects (`[{"name": …, "params": {…}}, …]`, the
/// model-version format); deserialising refuses duplicates and unphysical parameters.
/// Parses from / displays as the CLI spec ([`super::spec`]).
///
/// Building a set by [`EffectSet::with`], [`EffectSet::merged`] or
/// [`EffectSet::scaled`] does not check the parameters; [`EffectSet::validate`] does,
/// and everything that runs a set (the plant, the effects model) calls it.
#[derive(Clone, Copy, Serialize, Deserialize)]
#[serde(try_from = "Vec<Effect>", into = "Vec<Effect>")]
pub struct EffectSet {
    effects: [Effect; EffectName::COUNT],
    len: usize,
}

impl EffectSet {
    /// No effects: the nominal model.
    pub fn none() -> Self {
        Self {
            effects: [UNUSED; EffectName::COUNT],
            len: 0,
        }
    }

    /// The set of `effects`. Errors on a name given twice or an unphysical parameter.
    pub fn new(effects: impl IntoIterator<Item = Effect>) -> Result<Self, EffectsError> {
        let mut set = Self::none();
        for e in effects {
            if set.put(e).is_some() {
                return Err(EffectsError::Duplicate(e.name()));
            }
        }
        set.validate()?;
        Ok(set)
    }

    /// Only `name`, at its realistic magnitude ([`Effect::realistic`]).
    pub fn realistic(name: EffectName) -> Self {
        Self::none().with(Effect::realistic(name))
    }

    /// Every effect at its realistic magnitude.
    pub fn all_realistic() -> Self {
        EffectName::ALL
            .into_iter()
            .fold(Self::none(), |set, name| set.with(Effect::realistic(name)))
    }

    /// Inserts `effect`, returning the one of the same name it replaces.
    fn put(&mut self, effect: Effect) -> Option<Effect> {
        let name = effect.name();
        let at = self.effects[..self.len]
            .iter()
            .position(|e| e.name() >= name)
            .unwrap_or(self.len);
        if at < self.len && self.effects[at].name() == name {
            return Some(std::mem::replace(&mut self.effects[at], effect));
        }
        self.effects.copy_within(at..self.len, at + 1);
        self.effects[at] = effect;
        self.len += 1;
        None
    }

    /// `self` with `effect` added (replacing one of the same name).
    pub fn with(mut self, effect: Effect) -> Self {
        self.put(effect);
        self
    }

    /// `self` with `name` switched off.
    pub fn without(&self, name: EffectName) -> Self {
        let mut out = Self::none();
        for e in self.iter().filter(|e| e.name() != name) {
            out.put(*e);
        }
        out
    }

    /// `self` with every effect of `other` taken from `other`.
    pub fn merged(&self, other: &EffectSet) -> Self {
        other.iter().fold(*self, |set, e| set.with(*e))
    }

    /// The effect named `name`, if on.
    pub fn get(&self, name: EffectName) -> Option<Effect> {
        self.iter().find(|e| e.name() == name).copied()
    }

    /// Whether `name` is on.
    pub fn contains(&self, name: EffectName) -> bool {
        self.get(name).is_some()
    }

    /// The names of the effects that are on, in canonical order.
    pub fn enabled(&self) -> Vec<EffectName> {
        self.iter().map(Effect::name).collect()
    }

    /// The effects as a list.
    pub fn to_vec(&self) -> Vec<Effect> {
        self.iter().copied().collect()
    }

    /// Every effect at strength `k` (≥ 0, [`Effect::scaled`]): `k = 0` is "no effect"
    /// and `k = 1` is `self`; drag coefficients, wind, delay and angle are multiplied by
    /// `k`, the time constants move away from `nominal` by `k` times their deviation,
    /// the saturation limit is divided by `k` (and off at `k = 0`).
    pub fn scaled(&self, k: f64, nominal: &NominalParams) -> Self {
        let mut out = Self::none();
        for e in self.iter().filter_map(|e| e.scaled(k, nominal)) {
            out.put(e);
        }
        out
    }

    /// Checks every parameter against its physical range ([`Effect::validate`]).
    pub fn validate(&self) -> Result<(), EffectsError> {
        self.iter().try_for_each(Effect::validate)
    }

    /// The velocity-loop time constants in force: `time_constant`'s if on, else
    /// `nominal`'s.
    pub fn time_constants(&self, nominal: &NominalParams) -> NominalParams {
        match self.get(EffectName::TimeConstant) {
            Some(Effect::TimeConstant {
                tau_x_secs,
                tau_y_secs,
            }) => NominalParams {
                tau_x_secs,
                tau_y_secs,
            },
            _ => *nominal,
        }
    }

    /// The input delay, s (0 when off).
    pub fn delay_secs(&self) -> f64 {
        match self.get(EffectName::InputDelay) {
            Some(Effect::InputDelay { delay_secs }) => delay_secs,
            _ => 0.0,
        }
    }
}

impl Default for EffectSet {
    fn default() -> Self {
        Self::none()
    }
}

impl Deref for EffectSet {
    type Target = [Effect];

    fn deref(&self) -> &[Effect] {
        &self.effects[..self.len]
    }
}

impl PartialEq for EffectSet {
    fn eq(&self, other: &Self) -> bool {
        **self == **other
    }
}

impl fmt::Debug for EffectSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_list().entries(self.iter()).finish()
    }
}

impl<'a> IntoIterator for &'a EffectSet {
    type Item = &'a Effect;
    type IntoIter = std::slice::Iter<'a, Effect>;

    fn into_iter(self) -> Self::IntoIter {
        self.iter()
    }
}

impl IntoIterator for EffectSet {
    type Item = Effect;
    type IntoIter = std::iter::Take<std::array::IntoIter<Effect, { EffectName::COUNT }>>;

    fn into_iter(self) -> Self::IntoIter {
        self.effects.into_iter().take(self.len)
    }
}

impl TryFrom<Vec<Effect>> for EffectSet {
    type Error = EffectsError;

    fn try_from(effects: Vec<Effect>) -> Result<Self, Self::Error> {
        Self::new(effects)
    }
}

impl From<EffectSet> for Vec<Effect> {
    fn from(set: EffectSet) -> Self {
        set.to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_one_of_each_in_canonical_order() {
        let set = EffectSet::none()
            .with(Effect::InputDelay { delay_secs: 0.1 })
            .with(Effect::LinearDrag { c_per_sec: 0.2 })
            .with(Effect::InputDelay { delay_secs: 0.05 });
        assert_eq!(
            set.to_vec(),
            vec![
                Effect::LinearDrag { c_per_sec: 0.2 },
                Effect::InputDelay { delay_secs: 0.05 }
            ]
        );
        assert_eq!(set.delay_secs(), 0.05);
        assert_eq!(set.without(EffectName::InputDelay).len(), 1);
        assert!(matches!(
            EffectSet::new([
                Effect::LinearDrag { c_per_sec: 0.1 },
                Effect::LinearDrag { c_per_sec: 0.2 }
            ]),
            Err(EffectsError::Duplicate(EffectName::LinearDrag))
        ));
        assert!(EffectSet::new([Effect::LinearDrag { c_per_sec: -0.1 }]).is_err());
        assert_eq!(EffectSet::all_realistic().len(), EffectName::COUNT);
        assert_eq!(
            EffectSet::all_realistic().enabled(),
            EffectName::ALL.to_vec()
        );
    }

    #[test]
    fn serialises_as_the_model_version_list_and_refuses_bad_lists() {
        let set = EffectSet::realistic(EffectName::LinearDrag)
            .with(Effect::InputDelay { delay_secs: 0.08 });
        let json = serde_json::to_string(&set).unwrap();
        assert_eq!(
            json,
            r#"[{"name":"linear_drag","params":{"c_per_sec":0.4}},{"name":"input_delay","params":{"delay_secs":0.08}}]"#
        );
        assert_eq!(serde_json::from_str::<EffectSet>(&json).unwrap(), set);
        let dup = r#"[{"name":"input_delay","params":{"delay_secs":0.1}},{"name":"input_delay","params":{"delay_secs":0.2}}]"#;
        assert!(serde_json::from_str::<EffectSet>(dup).is_err());
        let negative = r#"[{"name":"quadratic_drag","params":{"c_per_m":-5.85}}]"#;
        let err = serde_json::from_str::<EffectSet>(negative).unwrap_err();
        assert!(err.to_string().contains("c_per_m"), "{err}");
    }
}
