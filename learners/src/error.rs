//! The learners' error type: what went wrong and where.

use std::path::PathBuf;

/// Everything that can go wrong while training, evaluating or loading.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// A config field holds a bad value.
    #[error("invalid config field `{field}`: {message}")]
    InvalidConfig {
        /// The field.
        field: String,
        /// What was received and what was expected.
        message: String,
    },
    /// A config could not be parsed (unknown key, wrong type).
    #[error("could not parse config: {0}")]
    Config(String),
    /// A request that cannot be carried out as given (command-line flags
    /// that conflict, a run folder in the way, a buffer too big for the
    /// machine); the text says what was given and what would work.
    #[error("{0}")]
    Usage(String),
    /// The world rejected something.
    #[error(transparent)]
    Env(#[from] env_core::EnvError),
    /// A loss or gradient became NaN or infinite.
    #[error("non-finite value at update {update}: {what}")]
    NonFinite {
        /// Update counter when it happened.
        update: u64,
        /// Which loss or gradient, and where it came from.
        what: String,
    },
    /// A checkpoint or replay file is missing, corrupted or of another version.
    #[error("checkpoint `{path}`: {message}")]
    Checkpoint {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A picture of a run could not be drawn.
    #[error("could not draw {0}")]
    Plot(String),
    /// A file could not be read or written.
    #[error("{action} `{path}`: {source}")]
    Io {
        /// What was attempted.
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The operating system's error.
        source: std::io::Error,
    },
}

/// Result alias of the learners.
pub type Result<T> = std::result::Result<T, LearnError>;
