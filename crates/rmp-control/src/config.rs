//! Configuration errors and validation helpers shared by every controller config.

/// A configuration that cannot be used, naming the field (a dotted path such as
/// `oriolo-regulator.kp1`) and what is wrong with it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A field has an invalid value.
    #[error("invalid `{field}`: {reason}")]
    Invalid {
        /// Dotted path of the field.
        field: String,
        /// What is wrong, with the offending value.
        reason: String,
    },
    /// The TOML text did not parse or did not match the config struct (the message from the
    /// parser names the key and line).
    #[error("cannot parse {what} config: {message}")]
    Parse {
        /// Which config (controller name).
        what: String,
        /// The parser's message.
        message: String,
    },
    /// The factory does not know this controller name.
    #[error("unknown controller `{0}` (known: {known})", known = crate::factory::CONTROLLER_NAMES.join(", "))]
    UnknownController(String),
    /// A design-time computation (Riccati, linearisation) failed for this configuration.
    #[error("cannot design `{what}`: {message}")]
    Design {
        /// Which controller.
        what: String,
        /// The underlying error.
        message: String,
    },
}

impl ConfigError {
    /// An [`ConfigError::Invalid`] for `field`.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::Invalid {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Prefix the field path with `prefix.` (for nested configs).
    pub fn within(self, prefix: &str) -> Self {
        match self {
            Self::Invalid { field, reason } => Self::Invalid {
                field: format!("{prefix}.{field}"),
                reason,
            },
            other => other,
        }
    }
}

/// `value` must be finite and strictly positive.
pub(crate) fn positive(field: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must be finite and > 0, got {value}"),
        ))
    }
}

/// `value` must be finite and ≥ 0.
pub(crate) fn non_negative(field: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must be finite and >= 0, got {value}"),
        ))
    }
}

/// `value` must be finite.
pub(crate) fn finite(field: &str, value: f64) -> Result<(), ConfigError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            format!("must be finite, got {value}"),
        ))
    }
}
