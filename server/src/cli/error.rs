//! The error that ends a command, and its exit code (2 = bad input, 1 = failure).

/// An error that ends the command.
#[derive(Debug, thiserror::Error)]
pub enum CliError {
    /// Bad input (files, flags, values): exit code 2.
    #[error("{0}")]
    Usage(String),
    /// Failure while working: exit code 1.
    #[error(transparent)]
    Failed(#[from] anyhow::Error),
}

impl CliError {
    /// Shorthand for a usage error.
    pub fn usage(msg: impl Into<String>) -> Self {
        Self::Usage(msg.into())
    }
}
