//! Configuration errors of the manipulation crate, naming the offending field as written in a config file.

use thiserror::Error;

/// A configuration value that fails a `validate()`; `field` is the dotted path (e.g. `ik.damping_max`).
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ConfigError {
    #[error("manipulation parameter `{field}` must be finite, got {value}")]
    NotFinite { field: String, value: f64 },
    #[error("manipulation parameter `{field}` must be > 0, got {value}")]
    NotPositive { field: String, value: f64 },
    #[error("manipulation parameter `{field}` must be >= 0, got {value}")]
    Negative { field: String, value: f64 },
    #[error("manipulation parameter `{field}` is inconsistent: {reason}")]
    Inconsistent { field: String, reason: String },
}

impl ConfigError {
    /// The offending field's dotted path.
    pub fn field(&self) -> &str {
        match self {
            ConfigError::NotFinite { field, .. }
            | ConfigError::NotPositive { field, .. }
            | ConfigError::Negative { field, .. }
            | ConfigError::Inconsistent { field, .. } => field,
        }
    }

    /// The same error with `prefix.` in front of its field (for nested configs).
    pub(crate) fn prefixed(self, prefix: &str) -> Self {
        let join = |f: String| format!("{prefix}.{f}");
        match self {
            ConfigError::NotFinite { field, value } => ConfigError::NotFinite {
                field: join(field),
                value,
            },
            ConfigError::NotPositive { field, value } => ConfigError::NotPositive {
                field: join(field),
                value,
            },
            ConfigError::Negative { field, value } => ConfigError::Negative {
                field: join(field),
                value,
            },
            ConfigError::Inconsistent { field, reason } => ConfigError::Inconsistent {
                field: join(field),
                reason,
            },
        }
    }
}

aerograsp_models::field_checks!(ConfigError);

pub(crate) fn inconsistent(field: &str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Inconsistent {
        field: field.into(),
        reason: reason.into(),
    }
}
