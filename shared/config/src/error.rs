//! What can go wrong with an ensemble file, as types a caller can match on; each prints as one
//! readable line.

/// A configuration error, printed as one line: `file:line: field: problem`.
#[derive(Debug, thiserror::Error)]
#[error("{file}{}: {field}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ConfigError {
    pub file: String,
    pub line: Option<usize>,
    pub field: String,
    pub message: String,
}

/// A value that fails a check of its section: the dotted field path as written in the file
/// (`process[2].rate_hz`, `failsafe.hold_s`) and what is wrong with it. [`ConfigError`] adds
/// the file and the line.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {message}")]
pub struct FieldError {
    pub field: String,
    pub message: String,
}

impl FieldError {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// [`crate::Ensemble::apply_variant`] was asked for a variant the file does not define.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("no variant {name:?} of role {role:?}")]
pub struct UnknownVariant {
    pub role: String,
    pub name: String,
}
