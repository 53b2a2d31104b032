//! Diagnostics on stderr through `tracing`, one plain format for every binary:
//! `PROCESS: message` at info, `PROCESS: warning: message` (error, debug, trace alike)
//! otherwise, with any structured fields after the message as `key=value`. The level is
//! set by `RUST_LOG` (`RUST_LOG=warn learner train …` keeps only warnings and errors,
//! `RUST_LOG=debug` adds the debug lines); the default is `info`. Child actors inherit
//! the learner's environment, so one `RUST_LOG` sets the level of the whole run.
//!
//! Progress lines and the JSON results on stdout are output, not diagnostics: they do
//! not go through here and no level hides them.

use std::fmt;
use tracing::{Event, Level, Subscriber};
use tracing_subscriber::EnvFilter;
use tracing_subscriber::fmt::format::Writer;
use tracing_subscriber::fmt::{FmtContext, FormatEvent, FormatFields};
use tracing_subscriber::registry::LookupSpan;

/// The environment variable that sets the level (`tracing_subscriber`'s convention).
pub const LEVEL_VAR: &str = "RUST_LOG";

/// Installs the stderr subscriber for `process` (the line prefix: the binary's name, or
/// e.g. `actor 3` for a rollout worker).
/// A malformed `RUST_LOG` falls back to `info` with a warning naming it. Calling it a
/// second time in one process does nothing.
pub fn init(process: impl Into<String>) {
    init_with(process, "info")
}

/// As [`init`], with `default` the filter used when `RUST_LOG` is unset or empty (e.g.
/// `info,some_crate=warn`).
pub fn init_with(process: impl Into<String>, default: &str) {
    let process = process.into();
    let (filter, bad) = match std::env::var(LEVEL_VAR) {
        Ok(v) if !v.trim().is_empty() => match EnvFilter::try_new(&v) {
            Ok(f) => (f, None),
            Err(e) => (
                EnvFilter::new(default),
                Some(format!("{LEVEL_VAR}={v:?}: {e}")),
            ),
        },
        _ => (EnvFilter::new(default), None),
    };
    let installed = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .event_format(Plain { process })
        .try_init()
        .is_ok();
    if let (true, Some(bad)) = (installed, bad) {
        tracing::warn!("ignoring a malformed {bad}; logging at {default}");
    }
}

/// `PROCESS: [level: ]message key=value …`
struct Plain {
    process: String,
}

impl<S, N> FormatEvent<S, N> for Plain
where
    S: Subscriber + for<'a> LookupSpan<'a>,
    N: for<'a> FormatFields<'a> + 'static,
{
    fn format_event(
        &self,
        ctx: &FmtContext<'_, S, N>,
        mut writer: Writer<'_>,
        event: &Event<'_>,
    ) -> fmt::Result {
        write!(writer, "{}: ", self.process)?;
        write!(writer, "{}", level_tag(*event.metadata().level()))?;
        ctx.field_format().format_fields(writer.by_ref(), event)?;
        writeln!(writer)
    }
}

/// What goes between the prefix and the message: nothing at info.
fn level_tag(level: Level) -> &'static str {
    match level {
        Level::ERROR => "error: ",
        Level::WARN => "warning: ",
        Level::INFO => "",
        Level::DEBUG => "debug: ",
        Level::TRACE => "trace: ",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_has_no_tag_and_the_others_are_named() {
        assert_eq!(level_tag(Level::INFO), "");
        assert_eq!(level_tag(Level::WARN), "warning: ");
        assert_eq!(level_tag(Level::ERROR), "error: ");
        assert_eq!(level_tag(Level::DEBUG), "debug: ");
    }
}
