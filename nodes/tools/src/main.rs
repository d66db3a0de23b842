//! `rpl`: inspect, transcode, publish and echo rpl-rs messages.

use std::{
    io::{BufRead, Write},
    time::{Duration, Instant},
};

use anyhow::{Context as _, anyhow, bail};
use clap::{Parser, Subcommand};
use rpl_msgs::{ALL_TYPES, MessageVisitor, RosMessage, find_type, visit_type};
use rpl_runtime::{CommonArgs, Qos, RplNode, Wake, dds};

#[derive(Parser)]
#[command(name = "rpl", version, about = "rpl-rs message and topic tool")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Message types: list, show, encode, decode.
    #[command(subcommand)]
    Msg(MsgCmd),
    /// Topics: echo, pub.
    #[command(subcommand)]
    Topic(TopicCmd),
}

#[derive(Subcommand)]
enum MsgCmd {
    /// List every message type.
    List,
    /// Print a type's definition; with --full, the schema with all dependencies.
    Show {
        /// e.g. unitree_hg/msg/LowCmd
        r#type: String,
        /// Include dependencies (ros2 bag / MCAP `ros2msg` schema layout).
        #[arg(long)]
        full: bool,
    },
    /// JSON lines on stdin -> hex CDR payloads (with encapsulation header) on stdout.
    Encode {
        /// Message type.
        r#type: String,
        /// Recompute checksums (Unitree CRC) before encoding.
        #[arg(long)]
        stamp_crc: bool,
    },
    /// Hex CDR payloads on stdin -> JSON lines on stdout.
    Decode {
        /// Message type.
        r#type: String,
    },
}

#[derive(clap::ValueEnum, Clone, Copy, Debug)]
enum QosArg {
    Sensor,
    Control,
    Command,
    Latched,
}

impl From<QosArg> for Qos {
    fn from(q: QosArg) -> Qos {
        match q {
            QosArg::Sensor => Qos::Sensor,
            QosArg::Control => Qos::Control,
            QosArg::Command => Qos::Command,
            QosArg::Latched => Qos::Latched,
        }
    }
}

#[derive(Subcommand)]
enum TopicCmd {
    /// Print each received message as a JSON line.
    Echo(EchoArgs),
    /// Publish a JSON message (or JSON lines from stdin).
    Pub(PubArgs),
}

#[derive(clap::Args)]
struct EchoArgs {
    /// Topic, e.g. rt/lowstate or /rpl/state.
    topic: String,
    /// Message type.
    r#type: String,
    /// Stop after this many messages (0 = until interrupted).
    #[arg(long, default_value_t = 0)]
    count: u64,
    /// Give up after this many seconds (exit status 2 if fewer than --count arrived).
    #[arg(long)]
    timeout: Option<f64>,
    /// QoS preset of the reader.
    #[arg(long, value_enum, default_value_t = QosArg::Control)]
    qos: QosArg,
    #[command(flatten)]
    common: CommonArgs,
}

#[derive(clap::Args)]
struct PubArgs {
    /// Topic.
    topic: String,
    /// Message type.
    r#type: String,
    /// The message as JSON, or `-` to publish JSON lines from stdin in order.
    message: String,
    /// Messages per second.
    #[arg(long, default_value_t = 10.0)]
    rate: f64,
    /// How many to publish (0 = until interrupted). With stdin input, the lines are cycled.
    #[arg(long, default_value_t = 1)]
    count: u64,
    /// Recompute checksums (Unitree CRC) before each publish.
    #[arg(long)]
    stamp_crc: bool,
    /// Wait until this many readers are discovered before publishing.
    #[arg(long, default_value_t = 0)]
    wait_readers: usize,
    /// Seconds to wait for --wait-readers.
    #[arg(long, default_value_t = 10.0)]
    wait_timeout: f64,
    /// QoS preset of the writer.
    #[arg(long, value_enum, default_value_t = QosArg::Control)]
    qos: QosArg,
    #[command(flatten)]
    common: CommonArgs,
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    match cli.cmd {
        Cmd::Msg(MsgCmd::List) => {
            for t in ALL_TYPES {
                println!("{}", t.full_name);
            }
            Ok(())
        }
        Cmd::Msg(MsgCmd::Show { r#type, full }) => {
            let t = find_type(&r#type).ok_or_else(|| unknown(&r#type))?;
            if full {
                print!("{}", t.ros2msg_schema());
            } else {
                print!("{}", t.definition);
            }
            Ok(())
        }
        Cmd::Msg(MsgCmd::Encode { r#type, stamp_crc }) => {
            struct V(bool);
            impl MessageVisitor for V {
                type Output = Result<usize, Box<dyn std::error::Error>>;
                fn visit<M: RosMessage>(self) -> Self::Output {
                    rpl_tools::encode_lines::<M>(
                        std::io::stdin().lock(),
                        std::io::stdout().lock(),
                        self.0,
                    )
                }
            }
            visit_type(&r#type, V(stamp_crc))
                .ok_or_else(|| unknown(&r#type))?
                .map_err(|e| anyhow!("{e}"))?;
            Ok(())
        }
        Cmd::Msg(MsgCmd::Decode { r#type }) => {
            struct V;
            impl MessageVisitor for V {
                type Output = Result<usize, Box<dyn std::error::Error>>;
                fn visit<M: RosMessage>(self) -> Self::Output {
                    rpl_tools::decode_lines::<M>(std::io::stdin().lock(), std::io::stdout().lock())
                }
            }
            visit_type(&r#type, V).ok_or_else(|| unknown(&r#type))?.map_err(|e| anyhow!("{e}"))?;
            Ok(())
        }
        Cmd::Topic(TopicCmd::Echo(args)) => {
            struct V(EchoArgs);
            impl MessageVisitor for V {
                type Output = anyhow::Result<()>;
                fn visit<M: RosMessage>(self) -> Self::Output {
                    echo::<M>(&self.0)
                }
            }
            let t = args.r#type.clone();
            visit_type(&t, V(args)).ok_or_else(|| unknown(&t))?
        }
        Cmd::Topic(TopicCmd::Pub(args)) => {
            struct V(PubArgs);
            impl MessageVisitor for V {
                type Output = anyhow::Result<()>;
                fn visit<M: RosMessage>(self) -> Self::Output {
                    publish::<M>(&self.0)
                }
            }
            let t = args.r#type.clone();
            visit_type(&t, V(args)).ok_or_else(|| unknown(&t))?
        }
    }
}

fn unknown(name: &str) -> anyhow::Error {
    anyhow!("unknown message type `{name}` (see `rpl msg list`)")
}

rpl_runtime::node_file! {
    /// Config of the topic tools (`--config FILE` / `--set key=value`): only the runtime section.
    #[derive(Default)]
    struct ToolConfig {}
}

fn tool_node(common: &CommonArgs) -> anyhow::Result<RplNode> {
    let config: ToolConfig = common.load_config(None)?;
    let name = format!("rpl_topic_{}", std::process::id());
    Ok(RplNode::start("/", &name, &config.runtime, common)?)
}

fn echo<M: RosMessage>(args: &EchoArgs) -> anyhow::Result<()> {
    let mut node = tool_node(&args.common)?;
    let mut sub = node.subscription::<M>(&args.topic, args.qos.into())?;
    let mut waiter = node.waiter()?;
    waiter.register(&mut sub)?;
    let deadline = args.timeout.map(|s| Instant::now() + Duration::from_secs_f64(s));
    let mut out = std::io::stdout().lock();
    let (mut n, mut bad_crc) = (0u64, 0u64);
    let done = |n: u64| args.count > 0 && n >= args.count;
    'outer: while !done(n) {
        let left = deadline.map(|d| d.saturating_duration_since(Instant::now()));
        if left == Some(Duration::ZERO) {
            break;
        }
        let counters = [("received", n), ("bad_crc", bad_crc)];
        if node.wait(&mut waiter, left, &counters)? == Wake::Shutdown {
            break;
        }
        while let Some((m, _)) = sub.take() {
            if m.checksum_ok() == Some(false) {
                bad_crc += 1;
                tracing::warn!(topic = %args.topic, "checksum mismatch");
            }
            writeln!(out, "{}", serde_json::to_string(&m)?)?;
            out.flush()?;
            n += 1;
            if done(n) {
                break 'outer;
            }
        }
    }
    eprintln!(
        "rpl topic echo: {} received, {} checksum mismatches, {} undecodable",
        n,
        bad_crc,
        sub.malformed()
    );
    if args.count > 0 && n < args.count {
        drop(node);
        std::process::exit(2);
    }
    Ok(())
}

fn publish<M: RosMessage>(args: &PubArgs) -> anyhow::Result<()> {
    if !(args.rate.is_finite() && args.rate > 0.0) {
        bail!("--rate must be a positive number");
    }
    let messages: Vec<M> = if args.message == "-" {
        let mut v = Vec::new();
        for (i, line) in std::io::stdin().lock().lines().enumerate() {
            let line = line?;
            if !line.trim().is_empty() {
                v.push(
                    serde_json::from_str(&line).with_context(|| format!("stdin line {}", i + 1))?,
                );
            }
        }
        v
    } else {
        vec![serde_json::from_str(&args.message).context("message JSON")?]
    };
    if messages.is_empty() {
        bail!("no message to publish");
    }
    let mut node = tool_node(&args.common)?;
    let mut publisher = node.publisher::<M>(&args.topic, args.qos.into())?;
    let mut waiter = node.waiter()?;
    if args.wait_readers > 0 {
        let deadline = Instant::now() + Duration::from_secs_f64(args.wait_timeout);
        while dds::discovered_readers(node.context(), &args.topic)? < args.wait_readers {
            if Instant::now() >= deadline {
                bail!(
                    "no {} reader(s) on {} after {} s",
                    args.wait_readers,
                    args.topic,
                    args.wait_timeout
                );
            }
            if node.wait(&mut waiter, Some(Duration::from_millis(50)), &[])? == Wake::Shutdown {
                return Ok(());
            }
        }
    }
    let period = Duration::from_secs_f64(1.0 / args.rate);
    let start = Instant::now();
    for (i, m) in messages.iter().cycle().enumerate() {
        if args.count > 0 && i as u64 >= args.count {
            break;
        }
        let mut m = m.clone();
        if args.stamp_crc {
            m.stamp_checksum();
        }
        if let Err(e) = publisher.publish(m) {
            tracing::warn!(error = %e, "publish failed");
        }
        let next = start + period * u32::try_from(i + 1).unwrap_or(u32::MAX);
        let counters = [("sent", publisher.sent()), ("failed", publisher.failed())];
        if node.wait(
            &mut waiter,
            Some(next.saturating_duration_since(Instant::now())),
            &counters,
        )? == Wake::Shutdown
        {
            break;
        }
    }
    eprintln!("rpl topic pub: {} sent, {} failed", publisher.sent(), publisher.failed());
    Ok(())
}
