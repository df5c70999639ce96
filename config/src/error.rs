//! Config errors: every one names the file, and where it can, the key path and line.

use std::fmt;
use std::path::PathBuf;

/// One validation problem: which key, on which line (when the file has it), and what.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Issue {
    /// The key path, e.g. `gpio.outputs.ok.offset` or `parts[1].bank`.
    pub key: String,
    /// The 1-based line that sets the key (or its table), if it is in the file.
    pub line: Option<usize>,
    /// What is wrong.
    pub message: String,
}

impl Issue {
    /// An issue at `key` (the line is filled in later from the source).
    pub fn new(key: impl Into<String>, message: impl Into<String>) -> Self {
        Self {
            key: key.into(),
            line: None,
            message: message.into(),
        }
    }
}

/// Why a config could not be loaded or is not valid.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not fit the schema (unknown key, wrong type).
    #[error("{}:{line}:{column}: {}{message}", path.display(), key.as_ref().map(|k| format!("{k}: ")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The key path at that place, when one is known.
        key: Option<String>,
        /// The parser's message.
        message: String,
    },
    /// The file parsed but some values are not acceptable.
    #[error("{}", Invalid { path, issues })]
    Invalid {
        /// The file (`<defaults>` for the built-in defaults).
        path: PathBuf,
        /// Every problem found.
        issues: Vec<Issue>,
    },
}

struct Invalid<'a> {
    path: &'a PathBuf,
    issues: &'a [Issue],
}

impl fmt::Display for Invalid<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.issues.len();
        write!(
            f,
            "{}: {n} invalid setting{}",
            self.path.display(),
            if n == 1 { "" } else { "s" }
        )?;
        for i in self.issues {
            match i.line {
                Some(l) => write!(
                    f,
                    "\n  {}:{l}: {}: {}",
                    self.path.display(),
                    i.key,
                    i.message
                )?,
                None => write!(f, "\n  {}: {}: {}", self.path.display(), i.key, i.message)?,
            }
        }
        Ok(())
    }
}

impl ConfigError {
    /// The validation issues, if this is [`ConfigError::Invalid`].
    pub fn issues(&self) -> &[Issue] {
        match self {
            ConfigError::Invalid { issues, .. } => issues,
            _ => &[],
        }
    }
}
