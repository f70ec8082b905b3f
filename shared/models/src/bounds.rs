//! The one rule for positive and non-negative parameters. Every crate that checks its parameters
//! (models, manipulation, disturbance, config) asks it and words the refusal in its own error type,
//! so "positive" means the same everywhere: finite and above zero (NaN and ±∞ never pass).

/// `value` is finite and > 0.
pub fn is_positive(value: f64) -> bool {
    value.is_finite() && value > 0.0
}

/// `value` is finite and ≥ 0.
pub fn is_non_negative(value: f64) -> bool {
    value.is_finite() && value >= 0.0
}

/// Which of the rules a field check applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rule {
    Finite,
    Positive,
    NonNegative,
}

impl Rule {
    /// Whether `value` passes.
    pub fn admits(self, value: f64) -> bool {
        match self {
            Rule::Finite => value.is_finite(),
            Rule::Positive => is_positive(value),
            Rule::NonNegative => is_non_negative(value),
        }
    }
}

/// Defines `finite`, `positive` and `non_negative` field checks (`fn(field: &str, value: f64) ->
/// Result<(), E>`) for an error enum `E` with `NotFinite`, `NotPositive` and `Negative` variants of
/// `{ field: String, value: f64 }`: a non-finite value is `NotFinite`, otherwise the [`Rule`]
/// decides.
#[macro_export]
macro_rules! field_checks {
    ($error:ident) => {
        pub(crate) fn finite(field: &str, value: f64) -> Result<(), $error> {
            checked($crate::bounds::Rule::Finite, field, value)
        }
        pub(crate) fn positive(field: &str, value: f64) -> Result<(), $error> {
            checked($crate::bounds::Rule::Positive, field, value)
        }
        pub(crate) fn non_negative(field: &str, value: f64) -> Result<(), $error> {
            checked($crate::bounds::Rule::NonNegative, field, value)
        }
        fn checked(rule: $crate::bounds::Rule, field: &str, value: f64) -> Result<(), $error> {
            use $crate::bounds::Rule;
            let field = || field.to_string();
            match rule {
                _ if rule.admits(value) => Ok(()),
                _ if !value.is_finite() => Err($error::NotFinite {
                    field: field(),
                    value,
                }),
                Rule::Positive => Err($error::NotPositive {
                    field: field(),
                    value,
                }),
                Rule::NonNegative => Err($error::Negative {
                    field: field(),
                    value,
                }),
                Rule::Finite => unreachable!("only a non-finite value fails Rule::Finite"),
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn positive_needs_finite_and_above_zero() {
        assert!(is_positive(1e-300));
        for v in [0.0, -0.0, -2.0, f64::NAN, f64::INFINITY] {
            assert!(!is_positive(v), "{v}");
        }
    }

    #[test]
    fn non_negative_admits_zero_too() {
        assert!(is_non_negative(0.0) && is_non_negative(-0.0) && is_non_negative(3.0));
        for v in [-1e-300, f64::NEG_INFINITY, f64::NAN, f64::INFINITY] {
            assert!(!is_non_negative(v), "{v}");
        }
    }

    #[derive(Debug, PartialEq)]
    pub(crate) enum Refused {
        NotFinite { field: String, value: f64 },
        NotPositive { field: String, value: f64 },
        Negative { field: String, value: f64 },
    }
    field_checks!(Refused);

    #[test]
    fn field_checks_name_the_field_and_say_why() {
        let f = |field: &str| field.to_string();
        assert_eq!(positive("a", 1.0), Ok(()));
        assert_eq!(non_negative("a", 0.0), Ok(()));
        assert_eq!(finite("a", -5.0), Ok(()));
        let nan = positive("a", f64::NAN).unwrap_err();
        assert!(matches!(nan, Refused::NotFinite { ref field, .. } if field == "a"));
        assert_eq!(
            positive("b", 0.0),
            Err(Refused::NotPositive {
                field: f("b"),
                value: 0.0
            })
        );
        assert_eq!(
            non_negative("c", -1.0),
            Err(Refused::Negative {
                field: f("c"),
                value: -1.0
            })
        );
        assert!(matches!(
            non_negative("d", f64::INFINITY),
            Err(Refused::NotFinite { .. })
        ));
    }
}
