//! `rpl-mcap`: tools for recordings. `recover` rewrites a file cut by a crash into a complete,
//! indexed MCAP; `info` prints what a file holds; `play` publishes it back onto DDS.

use std::{
    collections::HashMap,
    path::PathBuf,
    time::{Duration, Instant},
};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use rpl_msgs::{MessageVisitor, RosMessage, builtin_interfaces::Time, rosgraph_msgs::Clock};
use rpl_recorder::{
    CompressionKind,
    play::{Order, PlayItem, Selection, due, plan, steps},
    recover::recover,
};
use rpl_runtime::{CommonArgs, Publisher, Qos, RplNode, RuntimeConfig, Wake, dds};

#[derive(Parser)]
#[command(name = "rpl-mcap", about = "recordings: recover a cut file, show what a file holds")]
struct Args {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Rewrites a recording cut by a crash (no summary, maybe a half-written last chunk) into a
    /// complete, indexed MCAP holding every message of its complete chunks.
    Recover {
        /// The cut file.
        input: PathBuf,
        /// Where to write (default: `<input stem>.recovered.mcap` beside it).
        #[arg(short, long)]
        output: Option<PathBuf>,
        /// Chunk compression of the new file: zstd, lz4 or none.
        #[arg(long, default_value = "zstd")]
        compression: String,
    },
    /// Exports topics to an `.npz` of per-field arrays for training (numpy opens it): one
    /// array per numeric field, `<topic>/<field>`, plus `<topic>/log_time` and
    /// `<topic>/publish_time`; 32FC1 images as `<topic>/depth` `[n, h, w]`.
    Export {
        /// The recording (complete).
        file: PathBuf,
        /// Topic to export (repeatable; default: all).
        #[arg(long = "topic", value_name = "TOPIC")]
        topics: Vec<String>,
        /// Where to write (default: `<file stem>.npz` beside it).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
    /// Topics, types, message counts and time span of a complete file.
    Info {
        /// The file.
        file: PathBuf,
    },
    /// Publishes a recording back onto DDS at its recorded timing (log times), faster or
    /// slower (`--rate`), as fast as possible (`--rate 0`) or one step (one log time) per Enter
    /// (`--step`). Topics keep their recorded QoS class: `/rpl/bridge/status` latched, images
    /// sensor, the rest as the control path (reliable writer, never blocking).
    Play {
        /// The recording (complete; `rpl-mcap recover` a cut one first).
        file: PathBuf,
        /// Topic to play (repeatable; default: all).
        #[arg(long = "topic", value_name = "TOPIC")]
        topics: Vec<String>,
        /// Publish topic FROM on TO instead (repeatable).
        #[arg(long, value_name = "FROM=TO")]
        remap: Vec<String>,
        /// Speed factor on the recorded timing; 0 = as fast as possible.
        #[arg(long, default_value_t = 1.0)]
        rate: f64,
        /// Order and pace by `log` time (when the recorder received each message, as ros2 bag
        /// play does) or `publish` time (the writers' timestamps: the order the graph published
        /// in, exact for a recording made on one host).
        #[arg(long, default_value = "log")]
        order: String,
        /// Wait for Enter on stdin before each step.
        #[arg(long)]
        step: bool,
        /// Also publish `/clock` at each step's log time (when the recording's own `/clock`
        /// is not played).
        #[arg(long)]
        clock: bool,
        /// Before playing, wait up to this many seconds for a reader on every played topic (and
        /// a writer on every awaited one).
        #[arg(long, default_value_t = 0.0)]
        wait_for_readers: f64,
        /// Lockstep with the nodes under test: the recording's messages on TOPIC are not
        /// played but awaited; at each one the player waits until the live graph has published
        /// as many on TOPIC (e.g. `/rpl/action/lower` to replay into a policy one state at a
        /// time). Repeatable; best with `--rate 0`.
        #[arg(long = "await", value_name = "TOPIC")]
        await_topics: Vec<String>,
        /// Seconds to wait for an awaited message before failing.
        #[arg(long, default_value_t = 10.0)]
        await_timeout: f64,
        #[command(flatten)]
        common: CommonArgs,
    },
}

/// A publisher of one recorded topic, type erased: decodes the recorded CDR into its type and
/// publishes it.
trait Out {
    fn send(&mut self, cdr: &[u8]) -> anyhow::Result<()>;
}

struct TypedOut<M: RosMessage>(Publisher<M>);

impl<M: RosMessage> Out for TypedOut<M> {
    fn send(&mut self, cdr: &[u8]) -> anyhow::Result<()> {
        let m: M = rpl_runtime::cdr::decode(cdr)?;
        self.0.publish(m)?;
        Ok(())
    }
}

struct MakeOut<'a> {
    node: &'a mut RplNode,
    topic: &'a str,
    qos: Qos,
}

impl MessageVisitor for MakeOut<'_> {
    type Output = anyhow::Result<Box<dyn Out>>;
    fn visit<M: RosMessage>(self) -> Self::Output {
        Ok(Box::new(TypedOut(self.node.publisher::<M>(self.topic, self.qos)?)))
    }
}

fn qos_for(topic: &str, type_name: &str) -> Qos {
    if topic.ends_with("/status") {
        Qos::Latched
    } else if type_name.starts_with("sensor_msgs/") {
        Qos::Sensor
    } else {
        Qos::Control
    }
}

struct PlayArgs {
    rate: f64,
    step: bool,
    clock: bool,
    wait_for_readers: f64,
    await_topics: Vec<String>,
    await_timeout: f64,
}

/// Counts what arrives on an awaited topic.
trait Count {
    fn drain(&mut self) -> u64;
}

impl<M: RosMessage> Count for rpl_runtime::Subscription<M> {
    fn drain(&mut self) -> u64 {
        let mut n = 0;
        while self.take().is_some() {
            n += 1;
        }
        n
    }
}

struct MakeCount<'a> {
    node: &'a mut RplNode,
    waiter: &'a mut rpl_runtime::Waiter,
    topic: &'a str,
}

impl MessageVisitor for MakeCount<'_> {
    type Output = anyhow::Result<Box<dyn Count>>;
    fn visit<M: RosMessage>(self) -> Self::Output {
        let mut sub = self.node.subscription::<M>(self.topic, Qos::Monitor)?;
        self.waiter.register(&mut sub)?;
        Ok(Box::new(sub))
    }
}

/// An awaited topic: its live subscription, what arrived and what the recording had so far.
struct Awaited {
    sub: Box<dyn Count>,
    arrived: u64,
    expected: u64,
}

fn play(items: &[PlayItem], a: &PlayArgs, common: &CommonArgs) -> anyhow::Result<()> {
    let mut node = RplNode::start("/rpl", "player", &RuntimeConfig::default(), common)?;
    let mut waiter = node.waiter()?;
    let mut outs: HashMap<String, Box<dyn Out>> = HashMap::new();
    let mut awaited: HashMap<String, Awaited> = HashMap::new();
    for it in items {
        if a.await_topics.contains(&it.topic) {
            if !awaited.contains_key(&it.topic) {
                let make = MakeCount { node: &mut node, waiter: &mut waiter, topic: &it.topic };
                let sub = rpl_msgs::visit_type(&it.type_name, make).with_context(|| {
                    format!("topic {}: unknown type {}", it.topic, it.type_name)
                })??;
                awaited.insert(it.topic.clone(), Awaited { sub, arrived: 0, expected: 0 });
            }
        } else if !outs.contains_key(&it.topic) {
            let make = MakeOut {
                node: &mut node,
                topic: &it.topic,
                qos: qos_for(&it.topic, &it.type_name),
            };
            let out = rpl_msgs::visit_type(&it.type_name, make)
                .with_context(|| format!("topic {}: unknown type {}", it.topic, it.type_name))??;
            outs.insert(it.topic.clone(), out);
        }
    }
    let mut clock =
        if a.clock { Some(node.publisher::<Clock>("/clock", Qos::Control)?) } else { None };
    if a.wait_for_readers > 0.0 {
        let deadline = Instant::now() + Duration::from_secs_f64(a.wait_for_readers);
        let mut topics: Vec<&String> = outs.keys().collect();
        topics.sort();
        loop {
            let mut missing = Vec::new();
            for t in &topics {
                if dds::discovered_readers(node.context(), t)? == 0 {
                    missing.push(format!("{t} (a reader)"));
                }
            }
            for t in awaited.keys() {
                if dds::discovered_writers(node.context(), t)? == 0 {
                    missing.push(format!("{t} (a writer)"));
                }
            }
            if missing.is_empty() {
                break;
            }
            if Instant::now() > deadline {
                bail!("no reader after {} s on {}", a.wait_for_readers, missing.join(", "));
            }
            if node.wait(&mut waiter, Some(Duration::from_millis(50)), &[])? == Wake::Shutdown {
                return Ok(());
            }
        }
        // Let the readers' side of the match settle before the first message goes out.
        if node.wait(&mut waiter, Some(Duration::from_millis(300)), &[])? == Wake::Shutdown {
            return Ok(());
        }
    }
    let t0 = items.first().map_or(0, |i| i.time);
    let start = Instant::now();
    let (mut sent, mut failed) = (0u64, 0u64);
    let mut clock_ns = 0u64;
    let stdin = std::io::stdin();
    for range in steps(items) {
        let first = &items[range.start];
        if a.step {
            println!(
                "step at {:.3} s: {} messages (Enter to send)",
                (first.time - t0) as f64 * 1e-9,
                range.len()
            );
            let mut line = String::new();
            if stdin.read_line(&mut line)? == 0 {
                break;
            }
        } else if a.rate > 0.0 {
            let at = start + due(first, t0, a.rate);
            loop {
                let now = Instant::now();
                if now >= at {
                    break;
                }
                let c = [("sent", sent), ("failed", failed)];
                if node.wait(&mut waiter, Some(at - now), &c)? == Wake::Shutdown {
                    return Ok(());
                }
            }
        }
        if let Some(c) = clock.as_mut() {
            // Log time is the recording's sim time; it never goes back.
            clock_ns = clock_ns.max(first.log_time);
            let ns = clock_ns;
            let t = Time::from_nanos(i64::try_from(ns).unwrap_or(i64::MAX));
            let _ = c.publish(Clock { clock: t });
        }
        for it in &items[range] {
            if let Some(w) = awaited.get_mut(&it.topic) {
                w.expected += 1;
                let deadline = Instant::now() + Duration::from_secs_f64(a.await_timeout);
                loop {
                    w.arrived += w.sub.drain();
                    if w.arrived >= w.expected {
                        break;
                    }
                    let now = Instant::now();
                    if now >= deadline {
                        bail!(
                            "{} did not come within {} s (message {} on it; {} sent so far)",
                            it.topic,
                            a.await_timeout,
                            w.expected,
                            sent
                        );
                    }
                    let c = [("sent", sent), ("failed", failed)];
                    if node.wait(&mut waiter, Some(deadline - now), &c)? == Wake::Shutdown {
                        return Ok(());
                    }
                }
                continue;
            }
            match outs.get_mut(&it.topic).map(|o| o.send(&it.data)) {
                Some(Ok(())) => sent += 1,
                Some(Err(e)) => {
                    failed += 1;
                    tracing::warn!(topic = %it.topic, error = %e, "not sent");
                }
                None => failed += 1,
            }
        }
        node.heartbeat(0, "playing", &[("sent", sent), ("failed", failed)]);
    }
    // Let reliable readers fetch the last samples before the writers go away.
    let _ = node.wait(&mut waiter, Some(Duration::from_millis(500)), &[]);
    node.final_heartbeat("done", &[("sent", sent), ("failed", failed)]);
    println!("played {sent} messages ({failed} failed) in {:.2} s", start.elapsed().as_secs_f64());
    if failed > 0 {
        bail!("{failed} messages could not be published");
    }
    Ok(())
}

fn main() -> anyhow::Result<()> {
    match Args::parse().cmd {
        Cmd::Play {
            file,
            mut topics,
            remap,
            rate,
            order,
            step,
            clock,
            wait_for_readers,
            await_topics,
            await_timeout,
            common,
        } => {
            let order = match order.as_str() {
                "log" => Order::Log,
                "publish" => Order::Publish,
                other => bail!("--order {other}: expected log or publish"),
            };
            if !(rate.is_finite() && rate >= 0.0) {
                bail!("--rate {rate}: must be >= 0 (0 = as fast as possible)");
            }
            let await_topics: Vec<String> =
                await_topics.iter().map(|t| dds::ros_topic(t)).collect();
            if !topics.is_empty() {
                topics.extend(await_topics.iter().cloned());
            }
            let mut sel = Selection { order, topics, remap: Vec::new() };
            for r in &remap {
                let Some((a, b)) = r.split_once('=') else {
                    bail!("--remap {r}: expected FROM=TO")
                };
                sel.remap.push((a.to_string(), b.to_string()));
            }
            let bytes =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let items = plan(&bytes, &sel).with_context(|| file.display().to_string())?;
            let args =
                PlayArgs { rate, step, clock, wait_for_readers, await_topics, await_timeout };
            play(&items, &args, &common)?;
        }
        Cmd::Recover { input, output, compression } => {
            let compression = match compression.as_str() {
                "zstd" => CompressionKind::Zstd,
                "lz4" => CompressionKind::Lz4,
                "none" => CompressionKind::None,
                other => bail!("--compression {other}: expected zstd, lz4 or none"),
            };
            let output = output.unwrap_or_else(|| {
                let stem = input.file_stem().map(|s| s.to_string_lossy().into_owned());
                input.with_file_name(format!("{}.recovered.mcap", stem.unwrap_or_default()))
            });
            if output == input {
                bail!("the output would overwrite the input {}", input.display());
            }
            let bytes =
                std::fs::read(&input).with_context(|| format!("reading {}", input.display()))?;
            let file = std::fs::File::create(&output)
                .with_context(|| format!("creating {}", output.display()))?;
            let found = recover(
                &bytes,
                std::io::BufWriter::new(file),
                &output.display().to_string(),
                compression,
                1 << 20,
            )
            .with_context(|| format!("recovering {}", input.display()))?;
            match &found.stopped {
                Some(why) => {
                    println!("{}: cut ({why}); kept every complete chunk", input.display())
                }
                None if found.complete => println!("{}: complete, nothing lost", input.display()),
                None => println!("{}: ended without its data end record", input.display()),
            }
            println!(
                "wrote {}: {} messages on {} topics from {} chunks",
                output.display(),
                found.total(),
                found.messages.len(),
                found.chunks
            );
            for (topic, n) in &found.messages {
                println!("  {n:8}  {topic}");
            }
        }
        Cmd::Export { file, topics, output } => {
            let output = output.unwrap_or_else(|| file.with_extension("npz"));
            let bytes =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let sel = Selection { topics, ..Selection::default() };
            let arrays = rpl_recorder::export::arrays(&bytes, &sel)
                .with_context(|| file.display().to_string())?;
            let out = std::fs::File::create(&output)
                .with_context(|| format!("creating {}", output.display()))?;
            rpl_recorder::export::write_npz(&arrays, std::io::BufWriter::new(out))
                .with_context(|| format!("writing {}", output.display()))?;
            println!("wrote {}:", output.display());
            for (topic, a) in &arrays {
                println!(
                    "  {topic}: {} messages, {} columns{}{}",
                    a.count,
                    a.columns.len(),
                    if a.depth.is_some() { ", depth images" } else { "" },
                    if a.ragged.is_empty() {
                        String::new()
                    } else {
                        format!(
                            " (left out, length varies: {})",
                            a.ragged.iter().cloned().collect::<Vec<_>>().join(", ")
                        )
                    }
                );
            }
        }
        Cmd::Info { file } => {
            let bytes =
                std::fs::read(&file).with_context(|| format!("reading {}", file.display()))?;
            let summary = mcap::Summary::read(&bytes).ok().flatten().with_context(|| {
                format!(
                    "{} has no summary (cut by a crash?): try `rpl-mcap recover`",
                    file.display()
                )
            })?;
            let Some(stats) = &summary.stats else {
                bail!("{} has no statistics record", file.display());
            };
            let span = stats.message_end_time.saturating_sub(stats.message_start_time);
            println!(
                "{}: {} messages, {} chunks, {:.3} s ({} .. {} ns)",
                file.display(),
                stats.message_count,
                stats.chunk_count,
                span as f64 * 1e-9,
                stats.message_start_time,
                stats.message_end_time
            );
            let mut channels: Vec<_> = summary.channels.values().collect();
            channels.sort_by(|a, b| a.topic.cmp(&b.topic));
            for c in channels {
                let n = stats.channel_message_counts.get(&c.id).copied().unwrap_or(0);
                let ty = c.schema.as_ref().map_or("-", |s| s.name.as_str());
                println!("  {n:8}  {:<28} {ty}", c.topic);
            }
        }
    }
    Ok(())
}
