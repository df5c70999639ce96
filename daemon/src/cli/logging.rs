//! Owns the daemon's log output: the filter (`DCSPOSE_LOG` when set and not empty, else
//! `[logging] level`) and the line format (`[logging] timestamps`; no targets under
//! journald, which records the unit itself). Lines go to stderr without colour.

use std::ffi::OsString;

use dcspose_config::LoggingConfig;

/// The environment variable that overrides `[logging] level`.
pub const ENV_FILTER: &str = "DCSPOSE_LOG";

/// The filter directives to use: `env` (the value of [`ENV_FILTER`]) when set, not empty
/// and valid, else the config's level.
fn filter_text(cfg: &LoggingConfig, env: Option<OsString>) -> String {
    env.and_then(|v| v.into_string().ok())
        .filter(|v| !v.trim().is_empty())
        .filter(|v| tracing_subscriber::EnvFilter::try_new(v).is_ok())
        .unwrap_or_else(|| cfg.level.clone())
}

/// Sets up logging from `cfg` (the built-in defaults before a config is read).
pub fn init(cfg: &LoggingConfig) {
    let text = filter_text(cfg, std::env::var_os(ENV_FILTER));
    // A level the config crate refused is reported by validation; log at info meanwhile.
    let filter = tracing_subscriber::EnvFilter::try_new(&text)
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = std::env::var_os("JOURNAL_STREAM").is_some();
    let b = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(false)
        .with_target(!journald)
        .with_writer(std::io::stderr);
    let _ = if cfg.timestamps {
        b.try_init()
    } else {
        b.without_time().try_init()
    };
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_environment_overrides_the_level_when_set_and_valid() {
        let cfg = LoggingConfig {
            level: "warn,dcspose_daemon=debug".into(),
            timestamps: false,
        };
        assert_eq!(filter_text(&cfg, None), "warn,dcspose_daemon=debug");
        assert_eq!(filter_text(&cfg, Some("trace".into())), "trace");
        assert_eq!(filter_text(&cfg, Some(" ".into())), cfg.level);
        assert_eq!(filter_text(&cfg, Some("[[".into())), cfg.level);
    }
}
