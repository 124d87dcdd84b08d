//! The effect library's one error type: a bad parameter, a bad set, a bad CLI spec.

use super::name::{EffectName, UnknownEffect};

/// A bad effect parameter, a duplicate effect, or a bad CLI spec.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EffectsError {
    /// The name is not one of the library's effects.
    #[error(transparent)]
    UnknownEffect(#[from] UnknownEffect),
    /// The same effect was given twice.
    #[error("effect `{0}` given twice")]
    Duplicate(EffectName),
    /// Wrong number of `:`-separated values in a spec.
    #[error(
        "effect `{effect}` takes {expected} value(s) separated by `:`, got {found} in `{text}`"
    )]
    WrongArity {
        /// The effect.
        effect: EffectName,
        /// How many it takes.
        expected: usize,
        /// How many were given.
        found: usize,
        /// The value text.
        text: String,
    },
    /// A value in a spec is not a number.
    #[error("effect `{effect}`: `{text}` is not a number")]
    BadNumber {
        /// The effect.
        effect: EffectName,
        /// The offending text.
        text: String,
    },
    /// A parameter is outside its physical range (see [`super::effect::ParamSpec`]).
    #[error("effect `{effect}`: `{field}` = {value} is invalid: {reason}")]
    InvalidValue {
        /// The effect.
        effect: EffectName,
        /// The parameter's name.
        field: &'static str,
        /// The value.
        value: f64,
        /// The physical range it must be in.
        reason: &'static str,
    },
}
