//! Log lines: `tracing` events on stderr, as text or JSON, picked by a RUST_LOG-style filter.
//! What the libraries underneath log joins them: RustDDS (and everything else on the `log`
//! crate) through `tracing-log`'s `LogTracer`, iceoryx2 through a logger of its own interface
//! handed to it at start (see `iceoryx2_logs`).

use std::io::IsTerminal;
use tracing_subscriber::EnvFilter;

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LogFormat {
    /// One line per event: time, level, target, message, fields.
    Text,
    /// One JSON object per event (`timestamp`, `level`, `target`, `fields`).
    Json,
}

/// Checks a filter's syntax where clap parses the flag, so a typo is a usage error (exit 2).
pub fn parse_filter(s: &str) -> Result<String, String> {
    EnvFilter::try_new(s)
        .map(|_| s.to_string())
        .map_err(|e| format!("not a log filter ({e}); e.g. `info,rustdds=warn`"))
}

/// Installs the subscriber for the whole process (once, before any thread starts).
pub fn init(format: LogFormat, filter: &str) -> anyhow::Result<()> {
    let filter = EnvFilter::try_new(filter)?;
    let fmt = tracing_subscriber::fmt().with_writer(std::io::stderr).with_env_filter(filter);
    // `try_init` also installs the `LogTracer`: `log` records become events under this filter.
    match format {
        LogFormat::Text => fmt.with_ansi(std::io::stderr().is_terminal()).try_init(),
        LogFormat::Json => fmt.json().try_init(),
    }
    .map_err(|e| anyhow::anyhow!("cannot install the log subscriber: {e}"))?;
    #[cfg(feature = "shm")]
    iceoryx2_logs::route();
    Ok(())
}

/// iceoryx2 does not log through the `log` crate by default: its messages go to a logger of
/// its own interface (`iceoryx2_log::Log`), by default one that prints to the console. Its
/// `log` and `tracing` cargo features swap that default at link time, but each defines the
/// same symbol as the default `console` feature, which every other crate of the workspace
/// pulling iceoryx2 with default features turns on: the build would not link. So the logger
/// is set at run time instead (`set_logger`, honoured if it comes before iceoryx2's first
/// message), forwarding to `tracing` under the target `iceoryx2`; iceoryx2 filters by its own
/// level first, which is set to the most verbose level the filter lets through.
#[cfg(feature = "shm")]
mod iceoryx2_logs {
    use iceoryx2_log::{Log, LogLevel};
    use tracing::level_filters::LevelFilter;

    struct ToTracing;

    impl Log for ToTracing {
        fn log(&self, level: LogLevel, origin: std::fmt::Arguments, message: std::fmt::Arguments) {
            match level {
                LogLevel::Trace => tracing::trace!(target: "iceoryx2", origin = %origin, "{message}"),
                LogLevel::Debug => tracing::debug!(target: "iceoryx2", origin = %origin, "{message}"),
                LogLevel::Info => tracing::info!(target: "iceoryx2", origin = %origin, "{message}"),
                LogLevel::Warn => tracing::warn!(target: "iceoryx2", origin = %origin, "{message}"),
                LogLevel::Error | LogLevel::Fatal => {
                    tracing::error!(target: "iceoryx2", origin = %origin, fatal = level == LogLevel::Fatal, "{message}")
                }
            }
        }
    }

    static TO_TRACING: ToTracing = ToTracing;

    pub fn route() {
        iceoryx2::prelude::set_logger(&TO_TRACING);
        let level = match LevelFilter::current() {
            LevelFilter::TRACE => LogLevel::Trace,
            LevelFilter::DEBUG => LogLevel::Debug,
            LevelFilter::INFO => LogLevel::Info,
            LevelFilter::WARN => LogLevel::Warn,
            LevelFilter::ERROR => LogLevel::Error,
            _ => LogLevel::Fatal,
        };
        iceoryx2::prelude::set_log_level(level);
    }
}
