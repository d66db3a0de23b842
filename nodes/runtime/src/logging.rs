//! Structured logs through `tracing`, as text for people or JSON lines for tools. Records from
//! the `log` crate (RustDDS, ros2-client) are forwarded. Text is coloured only on a terminal.

use tracing_subscriber::{EnvFilter, fmt, prelude::*};

/// Log output format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum LogFormat {
    /// Human-readable lines on stderr.
    #[default]
    Text,
    /// One JSON object per line on stderr.
    Json,
}

/// Directives that keep the DDS stack to its errors (RustDDS warns about every unusable multicast
/// join and unconfirmed loopback route on loopback-only setups, which is expected there).
pub const DDS_QUIET: &str =
    "rustdds=error,rustdds::network::udp_listener=off,ros2_client=error,iceoryx2=warn";

/// Default filter: our crates at info, the DDS stack quiet.
pub const DEFAULT_FILTER: &str = "info";

/// Colours only on a terminal and without `NO_COLOR` (log files stay plain text).
fn ansi() -> bool {
    use std::io::IsTerminal;
    std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty())
}

/// Installs the global subscriber. `filter` is an `EnvFilter` directive (e.g. `debug` or
/// `info,rpl_bridge=trace`); the DDS stack stays quiet unless the filter names `rustdds` or
/// `ros2_client` itself. `RUST_LOG` is used when it is `None`. Calling it twice is harmless.
pub fn init(format: LogFormat, filter: Option<&str>) {
    let env = std::env::var("RUST_LOG").ok().filter(|f| !f.trim().is_empty());
    let f = filter.map(str::to_string).or(env).unwrap_or_else(|| DEFAULT_FILTER.to_string());
    let filter = if f.contains("rustdds") || f.contains("ros2_client") {
        EnvFilter::new(f)
    } else {
        EnvFilter::new(format!("{f},{DDS_QUIET}"))
    };
    let registry = tracing_subscriber::registry().with(filter);
    let result = match format {
        LogFormat::Text => {
            registry.with(fmt::layer().with_ansi(ansi()).with_writer(std::io::stderr)).try_init()
        }
        LogFormat::Json => registry
            .with(fmt::layer().json().flatten_event(true).with_writer(std::io::stderr))
            .try_init(),
    };
    // try_init also installs the log -> tracing bridge; an error means a subscriber exists.
    let _ = result;
}
