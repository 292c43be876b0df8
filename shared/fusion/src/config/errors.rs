//! Configuration errors and the checks that produce them: every problem of a document is
//! collected ([`ConfigErrors`]), each naming its origin (file) and dotted key, so a user fixes
//! them all in one pass.

use std::fmt;

use serde::de::DeserializeOwned;

/// One configuration problem: where, which key, what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    /// File (or other origin) of the document.
    pub origin: String,
    /// Dotted key path, e.g. `sensor[1].sigma_m`; empty for a syntax error.
    pub key: String,
    /// What is wrong and what is allowed.
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.key.is_empty() {
            write!(f, "{}: {}", self.origin, self.message)
        } else {
            write!(f, "{}: {}: {}", self.origin, self.key, self.message)
        }
    }
}

/// Every problem found in a configuration, in document order.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = self.0.len();
        write!(
            f,
            "{n} configuration error{}:",
            if n == 1 { "" } else { "s" }
        )?;
        for e in &self.0 {
            write!(f, "\n  - {e}")?;
        }
        Ok(())
    }
}

/// Collects errors for one origin.
pub(crate) struct Check<'a> {
    origin: &'a str,
    pub(crate) errors: Vec<ConfigError>,
}

impl<'a> Check<'a> {
    pub(crate) fn new(origin: &'a str) -> Self {
        Self {
            origin,
            errors: Vec::new(),
        }
    }

    pub(crate) fn fail(&mut self, key: impl Into<String>, message: impl Into<String>) {
        self.errors.push(ConfigError {
            origin: self.origin.to_owned(),
            key: key.into(),
            message: message.into(),
        });
    }

    /// `lo < v ≤ hi` (exclusive lower bound, finite).
    pub(crate) fn positive(&mut self, key: impl Into<String>, v: f64, hi: f64) {
        if !(v.is_finite() && v > 0.0 && v <= hi) {
            self.fail(key, format!("must be in (0, {hi}], got {v}"));
        }
    }

    pub(crate) fn int_range(&mut self, key: &str, v: u64, lo: u64, hi: u64) {
        if v < lo || v > hi {
            self.fail(key, format!("must be in [{lo}, {hi}], got {v}"));
        }
    }

    pub(crate) fn finish(self) -> Result<(), ConfigErrors> {
        if self.errors.is_empty() {
            Ok(())
        } else {
            Err(ConfigErrors(self.errors))
        }
    }
}

/// Parses `text` (from `origin`) as a `T` and checks it with `validate`; a syntax error, an
/// unknown key or a wrongly typed value is one error naming the origin and position.
pub(crate) fn parse_validated<T: DeserializeOwned>(
    text: &str,
    origin: &str,
    validate: impl FnOnce(&T, &str) -> Result<(), ConfigErrors>,
) -> Result<T, ConfigErrors> {
    let doc: T = toml::from_str(text).map_err(|e| {
        ConfigErrors(vec![ConfigError {
            origin: origin.to_owned(),
            key: String::new(),
            message: e.to_string().trim_end().replace('\n', "\n    "),
        }])
    })?;
    validate(&doc, origin)?;
    Ok(doc)
}
