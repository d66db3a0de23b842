//! `rpl-record`: records the configured topics to an MCAP file until stopped (SIGINT/SIGTERM),
//! then finishes the file (summary and index). See the crate docs.

use std::{
    collections::BTreeMap,
    sync::atomic::Ordering,
    time::{Duration, Instant},
};

use anyhow::{Context, bail};
use clap::Parser;
use rpl_msgs::{MessageVisitor, RosMessage};
use rpl_recorder::{McapSink, Record, RecorderFile, TopicQos, Writer};
use rpl_runtime::{CommonArgs, Qos, RplNode, Subscription, Waiter, Wake};

#[derive(Parser)]
#[command(name = "rpl-record", version, about = "record topics to MCAP (ros2 bag layout)")]
struct Args {
    /// Output file (default: the config's `recorder.output`).
    #[arg(long, short = 'o')]
    output: Option<std::path::PathBuf>,
    /// Metadata `KEY=VALUE` added to the file (repeatable), e.g. `policy=falcon_g1_29dof`.
    #[arg(long = "meta", value_name = "KEY=VALUE")]
    meta: Vec<String>,
    #[command(flatten)]
    common: CommonArgs,
}

/// One subscribed topic, type erased.
trait Tap {
    /// Takes every waiting message into the writer; returns how many arrived.
    fn drain(&mut self, writer: &Writer, now_ns: u64) -> u64;
    /// Messages that could not be decoded.
    fn malformed(&self) -> u64;
}

struct TypedTap<M: RosMessage> {
    sub: Subscription<M>,
    channel: u16,
    buf: Vec<u8>,
}

impl<M: RosMessage> Tap for TypedTap<M> {
    fn drain(&mut self, writer: &Writer, now_ns: u64) -> u64 {
        let mut n = 0;
        while let Some((m, info)) = self.sub.take() {
            n += 1;
            self.buf.clear();
            if rpl_runtime::cdr::encode_into(&m, &mut self.buf).is_err() {
                continue;
            }
            let publish = info.source_time.map_or(now_ns, |t| t.as_nanos().max(0) as u64);
            writer.push(Record {
                channel: self.channel,
                log_time: now_ns,
                publish_time: publish,
                data: self.buf.clone(),
            });
        }
        n
    }

    fn malformed(&self) -> u64 {
        self.sub.malformed()
    }
}

struct Subscribe<'a> {
    node: &'a mut RplNode,
    waiter: &'a mut Waiter,
    channel: u16,
    topic: &'a str,
    qos: Qos,
}

impl MessageVisitor for Subscribe<'_> {
    type Output = anyhow::Result<Box<dyn Tap>>;
    fn visit<M: RosMessage>(self) -> Self::Output {
        let channel = self.channel;
        let mut sub = self.node.subscription::<M>(self.topic, self.qos)?;
        self.waiter.register(&mut sub)?;
        Ok(Box::new(TypedTap { sub, channel, buf: Vec::with_capacity(1024) }))
    }
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    if args.common.config.is_none() {
        bail!("--config FILE is required (e.g. config/recorder/sim.yaml)");
    }
    let file: RecorderFile = args.common.load_config(None)?;
    let cfg = file.recorder;
    let output = args.output.clone().unwrap_or_else(|| cfg.output.clone().into());
    let mut metadata = cfg.metadata.clone();
    for m in &args.meta {
        let Some((k, v)) = m.split_once('=') else { bail!("--meta {m}: expected KEY=VALUE") };
        metadata.insert(k.to_string(), v.to_string());
    }
    if let Some(c) = &args.common.config {
        metadata.insert("recorder_config".into(), c.display().to_string());
    }
    if let Some(dir) = output.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let out =
        std::fs::File::create(&output).with_context(|| format!("creating {}", output.display()))?;
    let path = output.display().to_string();
    let mut sink = McapSink::new(
        std::io::BufWriter::with_capacity(1 << 20, out),
        &path,
        cfg.compression,
        cfg.chunk_size,
        &metadata,
    )?;
    if cfg.split.enabled() {
        // recording.mcap, then recording_1.mcap, recording_2.mcap... beside it.
        let stem = output.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let base = output.clone();
        sink = sink.split(
            cfg.split,
            Box::new(move |i| {
                let next = base.with_file_name(format!("{stem}_{i}.mcap"));
                let f = std::fs::File::create(&next)?;
                Ok((std::io::BufWriter::with_capacity(1 << 20, f), next.display().to_string()))
            }),
        );
    }
    let mut node = RplNode::start("/rpl", "recorder", &file.runtime, &args.common)?;
    let mut waiter = node.waiter()?;
    let mut taps: Vec<(String, Box<dyn Tap>, u64)> = Vec::new();
    for t in &cfg.topics {
        let qos = match t.qos {
            TopicQos::Monitor => Qos::Monitor,
            TopicQos::Latched => Qos::Latched,
            TopicQos::Sensor => Qos::Sensor,
        };
        let ty = rpl_msgs::find_type(&t.type_name)
            .ok_or_else(|| anyhow::anyhow!("topic {}: unknown type {}", t.topic, t.type_name))?;
        let channel = sink.channel(&t.topic, ty)?;
        let visit =
            Subscribe { node: &mut node, waiter: &mut waiter, channel, topic: &t.topic, qos };
        let tap = rpl_msgs::visit_type(&t.type_name, visit)
            .ok_or_else(|| anyhow::anyhow!("topic {}: unknown type {}", t.topic, t.type_name))??;
        taps.push((rpl_runtime::dds::ros_topic(&t.topic), tap, 0));
    }
    let mut next_channel = sink.next_channel_id();
    let writer = Writer::spawn(sink, cfg.queue, Duration::from_secs_f64(cfg.flush_period));
    tracing::info!(
        output = %path,
        topics = taps.len(),
        compression = ?cfg.compression,
        "recording"
    );
    let counters = |taps: &[(String, Box<dyn Tap>, u64)], w: &Writer| -> [(&'static str, u64); 5] {
        let c = w.counts();
        [
            ("received", taps.iter().map(|t| t.2).sum()),
            ("written", c.written.load(Ordering::Relaxed)),
            ("dropped_queue_full", c.dropped.load(Ordering::Relaxed)),
            ("write_errors", c.errors.load(Ordering::Relaxed)),
            ("malformed", taps.iter().map(|t| t.1.malformed()).sum()),
        ]
    };
    let mut last_discovery: Option<Instant> = None;
    let mut unknown = std::collections::BTreeSet::new();
    loop {
        if cfg.discover && last_discovery.is_none_or(|t| t.elapsed() >= Duration::from_millis(100))
        {
            last_discovery = Some(Instant::now());
            for (topic, type_name) in rpl_runtime::dds::discovered_publications(node.context()) {
                if taps.iter().any(|(t, _, _)| *t == topic) || unknown.contains(&topic) {
                    continue;
                }
                let Some(ty) = rpl_msgs::find_type(&type_name) else {
                    tracing::info!(%topic, type_name, "not recorded: a type the stack does not know");
                    unknown.insert(topic);
                    continue;
                };
                let channel = next_channel;
                next_channel += 1;
                writer.add_channel(channel, &topic, ty);
                let visit = Subscribe {
                    node: &mut node,
                    waiter: &mut waiter,
                    channel,
                    topic: &topic,
                    qos: Qos::Monitor,
                };
                let tap = rpl_msgs::visit_type(&type_name, visit)
                    .ok_or_else(|| anyhow::anyhow!("topic {topic}: unknown type {type_name}"))??;
                tracing::info!(%topic, type_name, "discovered: recording it");
                taps.push((topic, tap, 0));
            }
        }
        let c = counters(&taps, &writer);
        let wake = node.wait(&mut waiter, Some(Duration::from_millis(100)), &c)?;
        let now = node.clock().now_ns().max(0) as u64;
        for (_, tap, n) in &mut taps {
            *n += tap.drain(&writer, now);
        }
        if wake == Wake::Shutdown {
            break;
        }
    }
    // What arrived while stopping, and what is still on its way: the launcher stops the
    // recorder last, so the graph's last samples may still be in the sockets (on a loaded
    // machine, for hundreds of ms). Drain until nothing came for QUIET, at most STOP_DRAIN.
    const QUIET: Duration = Duration::from_millis(300);
    const STOP_DRAIN: Duration = Duration::from_secs(3);
    let stop = Instant::now();
    let mut last_sample = stop;
    loop {
        let now = node.clock().now_ns().max(0) as u64;
        let mut got = 0;
        for (_, tap, n) in &mut taps {
            let k = tap.drain(&writer, now);
            *n += k;
            got += k;
        }
        let t = Instant::now();
        if got > 0 {
            last_sample = t;
        }
        if t.duration_since(last_sample) >= QUIET || t.duration_since(stop) >= STOP_DRAIN {
            break;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let received: BTreeMap<String, u64> = taps.iter().map(|(t, _, n)| (t.clone(), *n)).collect();
    let dropped = writer.counts().dropped.load(Ordering::Relaxed);
    let final_counters = counters(&taps, &writer);
    let written = writer.finish()?;
    let total: u64 = written.values().map(|c| c.written).sum();
    node.final_heartbeat("stopped", &final_counters);
    tracing::info!(
        output = %path,
        written = total,
        dropped,
        per_topic = ?received,
        "recording finished"
    );
    Ok(())
}
