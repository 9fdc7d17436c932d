//! The one error type of env-core. Every variant says what was received and
//! what was expected, so that the Python bindings can pass the text through
//! unchanged.

use std::path::PathBuf;

/// Everything that can go wrong when building or stepping a world.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// A config field holds a value outside its documented range.
    #[error("invalid config field `{field}`: {message}")]
    InvalidConfig {
        /// Dotted path of the field, e.g. `comm.dropout`.
        field: String,
        /// What was received and what was expected.
        message: String,
    },
    /// A config file or override could not be parsed (unknown key, wrong type).
    #[error("could not parse config: {0}")]
    ConfigParse(String),
    /// An action value that cannot be clipped into range (NaN or infinite).
    #[error("invalid action for vehicle {vehicle}: {message}")]
    InvalidAction {
        /// Index of the vehicle whose action is bad.
        vehicle: usize,
        /// What was received and what was expected.
        message: String,
    },
    /// An invalid message value (NaN or infinite).
    #[error("invalid message from vehicle {vehicle}: {message}")]
    InvalidMessage {
        /// Index of the sending vehicle.
        vehicle: usize,
        /// What was received and what was expected.
        message: String,
    },
    /// A buffer handed to the world has the wrong length.
    #[error("wrong length for {what}: expected {expected} values, got {got}")]
    Shape {
        /// Which buffer.
        what: &'static str,
        /// Expected number of elements.
        expected: usize,
        /// Received number of elements.
        got: usize,
    },
    /// A map could not be built, read or written.
    #[error("map error: {0}")]
    Map(String),
    /// A file could not be read or written.
    #[error("{action} `{path}`: {source}")]
    Io {
        /// What was attempted ("could not read", ...).
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

impl EnvError {
    /// Shorthand for [`EnvError::InvalidConfig`].
    pub fn config(field: impl Into<String>, message: impl Into<String>) -> Self {
        EnvError::InvalidConfig {
            field: field.into(),
            message: message.into(),
        }
    }
}

/// Result alias used across env-core.
pub type Result<T> = std::result::Result<T, EnvError>;

/// `Ok` when a buffer handed to the world has the length it must have,
/// else [`EnvError::Shape`] naming it.
pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(EnvError::Shape {
            what,
            expected,
            got,
        })
    }
}
