//! Owns reading the configuration file: once at start and once per `SIGHUP`, each time
//! parsed and validated by [`crate::check::validate`] (the one validation). The rest of
//! the binary reads the current [`Config`] from here: the settings at start, the
//! estimator factory (start and reload), and the fake estimator's part names.

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use dcspose_config::{CheckOptions, Config, ConfigError, Loaded};

/// The configuration in use and where it comes from.
pub struct ConfigSource {
    path: Option<PathBuf>,
    /// Problems are errors (the real engine); off for `--fake-estimator`, which needs no
    /// camera, model or banks: they are logged as warnings.
    strict: bool,
    current: Mutex<Arc<Config>>,
}

impl ConfigSource {
    /// Takes the config parsed at start (`loaded`, from `path`) and validates it.
    pub fn new(path: Option<PathBuf>, strict: bool, loaded: Loaded) -> Result<Self, ConfigError> {
        check(&loaded, strict)?;
        Ok(Self {
            path,
            strict,
            current: Mutex::new(Arc::new(loaded.config)),
        })
    }

    /// The configuration in use.
    pub fn current(&self) -> Arc<Config> {
        self.current
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Reads the file again (`SIGHUP`); on success the new config is current and the
    /// previous one is returned (for [`ConfigSource::restore`]); on failure nothing changes.
    pub fn reload(&self) -> Result<Arc<Config>, ConfigError> {
        let loaded = dcspose_config::load(self.path.as_deref())?;
        check(&loaded, self.strict)?;
        Ok(self.replace(Arc::new(loaded.config)))
    }

    /// Makes `old` current again (a reload whose robot cell, model or banks failed).
    pub fn restore(&self, old: Arc<Config>) {
        self.replace(old);
    }

    fn replace(&self, new: Arc<Config>) -> Arc<Config> {
        std::mem::replace(
            &mut *self.current.lock().unwrap_or_else(|e| e.into_inner()),
            new,
        )
    }
}

/// Logs the load warnings and validates; not `strict`, problems are warnings.
fn check(loaded: &Loaded, strict: bool) -> Result<(), ConfigError> {
    for w in &loaded.warnings {
        tracing::warn!("{w}");
    }
    match crate::check::validate(
        loaded,
        CheckOptions {
            check_files: strict,
        },
    ) {
        Err(e) if !strict => {
            tracing::warn!(
                "{:#} (ignored with --fake-estimator)",
                anyhow::Error::from(e)
            );
            Ok(())
        }
        other => other,
    }
}
