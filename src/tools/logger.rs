//! The host tools' logger: `log` records of the library, one line each on standard error.
//!
//! The level comes from the environment variable `UGV_LOG` (`off`, `error`, `warn`, `info`,
//! `debug`, `trace`; default `warn`), so a tool's own output on standard output is never
//! mixed with records. The real-time vehicle task installs its own logger (a deferred ring,
//! `runtime::log`), not this one.

use std::io::Write as _;

/// The environment variable that sets the level.
pub const ENV: &str = "UGV_LOG";

/// Writes each enabled record as `[level target] message` to standard error.
struct Stderr {
    level: log::LevelFilter,
}

impl log::Log for Stderr {
    fn enabled(&self, m: &log::Metadata<'_>) -> bool {
        m.level() <= self.level
    }

    fn log(&self, r: &log::Record<'_>) {
        if self.enabled(r.metadata()) {
            let mut err = std::io::stderr().lock();
            // A closed standard error loses the record; nothing else can be done with it.
            let _ = writeln!(
                err,
                "[{} {}] {}",
                level_name(r.level()),
                r.target(),
                r.args()
            );
        }
    }

    fn flush(&self) {
        let _ = std::io::stderr().flush();
    }
}

/// The level's name in lower case (no allocation: a record may come from a running task).
fn level_name(l: log::Level) -> &'static str {
    match l {
        log::Level::Error => "error",
        log::Level::Warn => "warn",
        log::Level::Info => "info",
        log::Level::Debug => "debug",
        log::Level::Trace => "trace",
    }
}

/// The level `UGV_LOG` asks for; `Err` holds the text when it names no level.
pub fn level_from(value: Option<&str>) -> Result<log::LevelFilter, String> {
    match value {
        None | Some("") => Ok(log::LevelFilter::Warn),
        Some(v) => v.parse().map_err(|_| v.to_string()),
    }
}

/// Installs the logger (once; a second call keeps the first).
///
/// # Errors
/// The text of `UGV_LOG` when it names no level; the logger is then installed at `warn`.
pub fn init() -> Result<(), String> {
    let value = std::env::var(ENV).ok();
    let (level, bad) = match level_from(value.as_deref()) {
        Ok(l) => (l, None),
        Err(v) => (log::LevelFilter::Warn, Some(v)),
    };
    let logger: &'static Stderr = Box::leak(Box::new(Stderr { level }));
    if log::set_logger(logger).is_ok() {
        log::set_max_level(level);
    }
    match bad {
        None => Ok(()),
        Some(v) => Err(v),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_parse_and_default_to_warn() {
        assert_eq!(level_from(None), Ok(log::LevelFilter::Warn));
        assert_eq!(level_from(Some("")), Ok(log::LevelFilter::Warn));
        assert_eq!(level_from(Some("debug")), Ok(log::LevelFilter::Debug));
        assert_eq!(level_from(Some("OFF")), Ok(log::LevelFilter::Off));
        assert_eq!(level_from(Some("loud")), Err("loud".to_string()));
    }
}
