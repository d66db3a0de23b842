//! Structured logs through `tracing`, as text for people or JSON lines for tools. Records from
//! the `log` crate (RustDDS, ros2-client) are forwarded.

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

/// Default filter: our crates at info; the DDS stack only on errors (RustDDS warns about every
/// unusable multicast join on loopback-only setups, which is expected there).
pub const DEFAULT_FILTER: &str =
    "info,rustdds=error,rustdds::network::udp_listener=off,ros2_client=error,iceoryx2=warn";

/// Installs the global subscriber. `filter` is an `EnvFilter` directive (e.g. `debug` or
/// `info,rpl_bridge=trace`); `RUST_LOG` is used when it is `None`. Calling it twice is harmless.
pub fn init(format: LogFormat, filter: Option<&str>) {
    let filter = match filter {
        Some(f) => EnvFilter::new(f),
        None => {
            EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new(DEFAULT_FILTER))
        }
    };
    let registry = tracing_subscriber::registry().with(filter);
    let result = match format {
        LogFormat::Text => registry.with(fmt::layer().with_writer(std::io::stderr)).try_init(),
        LogFormat::Json => registry
            .with(fmt::layer().json().flatten_event(true).with_writer(std::io::stderr))
            .try_init(),
    };
    // try_init also installs the log -> tracing bridge; an error means a subscriber exists.
    let _ = result;
}
