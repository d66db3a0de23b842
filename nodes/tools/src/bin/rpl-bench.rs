//! `rpl-bench transport`: round-trip latency of the runtime's two transports, DDS (RustDDS over
//! loopback UDP) and iceoryx2 shared memory, on the same payloads, between two processes.
//!
//! The parent publishes a `sensor_msgs/Image` ping whose `data` has the payload size; a child
//! process (this binary, `echo` mode) republishes each ping it receives as a pong. Both sides use
//! `RplNode` publishers and subscriptions, i.e. exactly the code nodes use, including CDR
//! encoding and decoding. The table gives the one-way latency (half the round trip).

use std::{
    process::{Child, Command, Stdio},
    time::{Duration, Instant},
};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand, ValueEnum};
use rpl_msgs::{builtin_interfaces::Time, sensor_msgs::Image};
use rpl_runtime::{CommonArgs, Qos, RplNode, RuntimeConfig, Wake, dds::Network, shm::ShmConfig};

#[derive(Parser)]
#[command(name = "rpl-bench", about = "rpl-rs benchmarks")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// DDS vs shared memory round trips between two processes; prints a table.
    Transport {
        /// Round trips per payload and transport.
        #[arg(long, default_value_t = 2000)]
        iterations: usize,
        /// Payload sizes in bytes (comma separated).
        #[arg(long, value_delimiter = ',', default_values_t = [64usize, 1024, 10_368, 129_600, 1_048_576])]
        sizes: Vec<usize>,
        /// DDS domain for the runs.
        #[arg(long, default_value_t = 77)]
        domain_id: u16,
    },
    /// Internal: the echo side.
    #[command(hide = true)]
    Echo {
        #[arg(long, value_enum)]
        transport: Transport,
        #[arg(long)]
        domain_id: u16,
        #[arg(long)]
        prefix: String,
    },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Transport {
    Dds,
    Shm,
}

const PING: &str = "/rpl_bench/ping";
const PONG: &str = "/rpl_bench/pong";
/// `encoding` of the ping that tells the echo process to exit.
const STOP: &str = "stop";

fn node(name: &str, transport: Transport, domain_id: u16, prefix: &str) -> anyhow::Result<RplNode> {
    let mut config = RuntimeConfig::default();
    config.dds.network = Network::Loopback;
    config.dds.domain_id = Some(domain_id);
    config.heartbeat_period = 3600.0;
    if transport == Transport::Shm {
        config.shm = ShmConfig { prefix: prefix.into(), topics: vec![PING.into(), PONG.into()] };
    }
    let log = "warn,rustdds=error,rustdds::network::udp_listener=off,ros2_client=error";
    let args = CommonArgs { log: Some(log.into()), ..CommonArgs::default() };
    Ok(RplNode::start("/rpl_bench", name, &config, &args)?)
}

fn echo(transport: Transport, domain_id: u16, prefix: &str) -> anyhow::Result<()> {
    let mut node = node("echo", transport, domain_id, prefix)?;
    let mut ping = node.subscription::<Image>(PING, Qos::Command)?;
    let mut pong = node.publisher::<Image>(PONG, Qos::Command)?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut ping)?;
    loop {
        if node.wait(&mut waiter, Some(Duration::from_secs(30)), &[])? != Wake::Ready {
            return Ok(());
        }
        while let Some((m, _)) = ping.take() {
            if m.encoding == STOP {
                // Leave cleanly so the shared-memory resources are removed.
                return Ok(());
            }
            pong.publish(m)?;
        }
    }
}

struct Row {
    size: usize,
    transport: Transport,
    one_way_us: Vec<f64>,
    lost: usize,
}

fn run_one(
    size: usize,
    transport: Transport,
    iterations: usize,
    domain_id: u16,
) -> anyhow::Result<Row> {
    // One fixed namespace (iceoryx2 keeps a tiny counter file per namespace); concurrent runs
    // stay apart through the DDS domain and the topic names below.
    let prefix = "rplbench_".to_string();
    let exe = std::env::current_exe().context("own path")?;
    let mut child: Child = Command::new(exe)
        .args(["echo", "--transport", if transport == Transport::Dds { "dds" } else { "shm" }])
        .args(["--domain-id", &domain_id.to_string(), "--prefix", &prefix])
        .stdin(Stdio::null())
        .spawn()
        .context("spawn echo process")?;
    let result = (|| -> anyhow::Result<Row> {
        let mut node = node("ping", transport, domain_id, &prefix)?;
        let mut ping = node.publisher::<Image>(PING, Qos::Command)?;
        let mut pong = node.subscription::<Image>(PONG, Qos::Command)?;
        let mut waiter = node.waiter()?;
        waiter.register(&mut pong)?;
        let mut msg = Image {
            height: 1,
            width: u32::try_from(size).unwrap_or(u32::MAX),
            encoding: "8UC1".into(),
            step: u32::try_from(size).unwrap_or(u32::MAX),
            data: (0..size).map(|i| i as u8).collect(),
            ..Image::default()
        };
        // Warm up until the echo answers (discovery, first allocations).
        let warm_deadline = Instant::now() + Duration::from_secs(20);
        let mut seq = 0u32;
        'warm: loop {
            if Instant::now() > warm_deadline {
                bail!("echo process never answered ({transport:?})");
            }
            seq += 1;
            msg.header.stamp = Time { sec: 0, nanosec: seq };
            ping.publish(msg.clone())?;
            node.wait(&mut waiter, Some(Duration::from_millis(50)), &[])?;
            while let Some((m, _)) = pong.take() {
                if m.header.stamp.nanosec == seq {
                    break 'warm;
                }
            }
        }
        let mut samples = Vec::with_capacity(iterations);
        let mut lost = 0;
        for _ in 0..iterations + 50 {
            seq += 1;
            msg.header.stamp = Time { sec: 0, nanosec: seq };
            let t0 = Instant::now();
            ping.publish(msg.clone())?;
            let deadline = t0 + Duration::from_secs(1);
            let mut got = false;
            while !got && Instant::now() < deadline {
                waiter.wait(Some(deadline.saturating_duration_since(Instant::now())))?;
                while let Some((m, _)) = pong.take() {
                    if m.header.stamp.nanosec == seq {
                        got = true;
                    }
                }
            }
            if got {
                samples.push(t0.elapsed().as_secs_f64() * 1e6 / 2.0);
            } else {
                lost += 1;
            }
        }
        // The first 50 settle caches and buffers.
        let one_way_us = samples.split_off(samples.len().min(50));
        for _ in 0..20 {
            ping.publish(Image { encoding: STOP.into(), ..Image::default() })?;
            if child.try_wait().ok().flatten().is_some() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Ok(Row { size, transport, one_way_us, lost })
    })();
    if child.try_wait().ok().flatten().is_none() {
        let _ = child.kill();
    }
    let _ = child.wait();
    result
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i]
}

fn main() -> anyhow::Result<()> {
    match Cli::parse().cmd {
        Cmd::Echo { transport, domain_id, prefix } => echo(transport, domain_id, &prefix),
        Cmd::Transport { iterations, sizes, domain_id } => {
            println!("One-way latency between two processes (half of a ping-pong round trip),");
            println!("{iterations} round trips each; payload = sensor_msgs/Image data bytes.\n");
            println!("| payload | transport | p50 us | p90 us | p99 us | max us | lost |");
            println!("|---:|---|---:|---:|---:|---:|---:|");
            for (k, &size) in sizes.iter().enumerate() {
                for transport in [Transport::Dds, Transport::Shm] {
                    let domain = domain_id
                        + u16::try_from(2 * k).unwrap_or(0)
                        + u16::from(transport == Transport::Shm);
                    let mut row = run_one(size, transport, iterations, domain)?;
                    row.one_way_us.sort_by(f64::total_cmp);
                    let s = &row.one_way_us;
                    println!(
                        "| {} | {:?} | {:.1} | {:.1} | {:.1} | {:.1} | {} |",
                        row.size,
                        row.transport,
                        percentile(s, 0.5),
                        percentile(s, 0.9),
                        percentile(s, 0.99),
                        s.last().copied().unwrap_or(f64::NAN),
                        row.lost
                    );
                }
            }
            Ok(())
        }
    }
}
