//! `rpl-recorder`: records topics to MCAP the way `ros2 bag record -s mcap` does, so ROS 2 tools,
//! Foxglove and MCAP/rosbags readers open the files: profile `ros2`, one schema per type with
//! encoding `ros2msg` (the full definition, then each dependency under a line of 80 `=` and
//! `MSG: pkg/msg/Type`), channels with message encoding `cdr` under the ROS 2 topic name
//! (`rt/lowstate` is `/lowstate`), log and publish times in nanoseconds, chunks compressed with
//! zstd or lz4, metadata (robot, policy, config, git revision...).
//!
//! - [`RecorderConfig`]: the `recorder:` section of the node's config.
//! - [`McapSink`]: the file writer (pure: any `Write + Seek`), counting what it wrote per topic.
//! - [`Writer`]: the sink on its own thread behind a bounded queue: a full queue drops the
//!   message and counts it, it never blocks the receiving loop.
//!
//! - [`export`]: topics as per-field arrays in an `.npz`, for training.
//! - [`play`]: what a replay publishes and when (selection, remapping, rate, steps).
//! - [`recover::recover`]: rewrites a file cut by a crash (readable up to its last complete chunk;
//!   chunks are closed at least every `flush_period`) into a complete, indexed one.
//!
//! Files can be split by size or duration ([`SplitConfig`]); besides the configured topics it can
//! record every discovered one whose type the stack knows (`discover`). It does not record
//! types it does not know (no dynamic types) and reads no ROS 2 bag (`.db3`) files.

pub mod export;
pub mod play;
pub mod recover;

use std::{
    collections::{BTreeMap, HashMap},
    io::{Seek, Write},
    sync::{
        Arc,
        atomic::{AtomicU64, Ordering},
        mpsc,
    },
    thread::JoinHandle,
    time::{Duration, Instant},
};

use rpl_msgs::TypeDescription;
use rpl_runtime::config::{KeyError, Validate};
use serde::Deserialize;

/// Errors of the recorder.
#[derive(Debug, thiserror::Error)]
pub enum RecorderError {
    /// The MCAP writer failed (disk full, closed file...).
    #[error("writing {path}: {message}")]
    Write {
        /// The file.
        path: String,
        /// What failed.
        message: String,
    },
    /// A recording could not be read (not MCAP, cut, a topic it lacks...).
    #[error("reading the recording: {0}")]
    Read(String),
    /// A configured type is not one the stack knows.
    #[error("topic {topic}: unknown message type {type_name} (see `rpl msg list`)")]
    UnknownType {
        /// The topic.
        topic: String,
        /// The type.
        type_name: String,
    },
}

/// Chunk compression.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum CompressionKind {
    /// zstd (ros2 bag's default for MCAP).
    #[default]
    Zstd,
    /// lz4: faster, larger.
    Lz4,
    /// Uncompressed chunks.
    None,
}

/// QoS a topic is recorded with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum TopicQos {
    /// Best effort, deep history: never holds a writer back (control streams, commands, health).
    #[default]
    Monitor,
    /// Reliable, transient local: latched status topics.
    Latched,
    /// Best effort, keep last 5: sensor streams.
    Sensor,
}

/// One recorded topic.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TopicSpec {
    /// Topic (`rt/lowstate` or `/rpl/state` spelling).
    pub topic: String,
    /// Message type, `pkg/msg/Type`.
    #[serde(rename = "type")]
    pub type_name: String,
    /// QoS to subscribe with.
    #[serde(default)]
    pub qos: TopicQos,
}

rpl_runtime::node_file! {
    /// A recorder config file: `runtime:` (node runtime) and `recorder:` (what and how).
    #[derive(Debug, Clone)]
    pub struct RecorderFile {
        /// What to record, how.
        pub recorder: RecorderConfig,
    }
}

impl RecorderConfig {
    /// Whether a sample of `topic` is recorded: every topic with `discover`, else the listed
    /// ones (either spelling: `rt/lowstate` or `/rt/lowstate`).
    pub fn records(&self, topic: &str) -> bool {
        let ros = rpl_runtime::dds::ros_topic(topic);
        self.discover || self.topics.iter().any(|t| rpl_runtime::dds::ros_topic(&t.topic) == ros)
    }
}

/// The `recorder:` section.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RecorderConfig {
    /// Output file (`--output` replaces it).
    #[serde(default = "d_output")]
    pub output: String,
    /// Chunk compression.
    #[serde(default)]
    pub compression: CompressionKind,
    /// Uncompressed bytes per chunk.
    #[serde(default = "d_chunk")]
    pub chunk_size: u64,
    /// A chunk is closed at least this often (s), so a crash loses at most this much.
    #[serde(default = "d_flush")]
    pub flush_period: f64,
    /// Messages the writer thread may lag behind before new ones are dropped (and counted).
    #[serde(default = "d_queue")]
    pub queue: usize,
    /// The topics.
    #[serde(default)]
    pub topics: Vec<TopicSpec>,
    /// Also record every ROS 2 topic that discovery finds a writer of and whose type the stack
    /// knows (checked every 0.1 s; QoS `monitor`). Messages sent before a topic is found are
    /// not recorded.
    #[serde(default)]
    pub discover: bool,
    /// Extra metadata written into the file (`rpl_recorder` record), e.g. robot and policy.
    #[serde(default)]
    pub metadata: BTreeMap<String, String>,
    /// Splitting into several files (off by default).
    #[serde(default)]
    pub split: SplitConfig,
}

/// When a recording goes on in a new file: `recording.mcap`, then `recording_1.mcap`,
/// `recording_2.mcap`... Each file is complete on its own (schemas, channels, metadata with its
/// `split_index`). 0 turns a limit off.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct SplitConfig {
    /// Uncompressed message bytes per file.
    #[serde(default)]
    pub max_bytes: u64,
    /// Seconds of log time per file.
    #[serde(default)]
    pub max_duration: f64,
}

impl SplitConfig {
    /// Whether any limit is on.
    pub fn enabled(&self) -> bool {
        self.max_bytes > 0 || self.max_duration > 0.0
    }
}

fn d_output() -> String {
    "recording.mcap".into()
}
fn d_chunk() -> u64 {
    1 << 20
}
fn d_flush() -> f64 {
    1.0
}
fn d_queue() -> usize {
    16_384
}

impl Validate for RecorderConfig {
    fn validate(&self) -> Result<(), KeyError> {
        if self.output.is_empty() {
            return Err(KeyError::new("output", "must name a file"));
        }
        if self.chunk_size < 1024 {
            return Err(KeyError::new("chunk_size", "must be at least 1024 bytes"));
        }
        if !(self.flush_period.is_finite() && self.flush_period > 0.0) {
            return Err(KeyError::new("flush_period", "must be > 0 s"));
        }
        if self.queue == 0 {
            return Err(KeyError::new("queue", "must be at least 1"));
        }
        if self.topics.is_empty() && !self.discover {
            return Err(KeyError::new("topics", "needs at least one topic (or discover: true)"));
        }
        if !(self.split.max_duration.is_finite() && self.split.max_duration >= 0.0) {
            return Err(KeyError::new("split.max_duration", "must be >= 0 s (0: no limit)"));
        }
        if self.split.max_bytes > 0 && self.split.max_bytes < self.chunk_size {
            return Err(KeyError::new("split.max_bytes", "must be at least chunk_size (or 0)"));
        }
        for (i, t) in self.topics.iter().enumerate() {
            if rpl_msgs::find_type(&t.type_name).is_none() {
                return Err(KeyError::new(
                    format!("topics[{i}].type"),
                    format!("unknown message type {} (see `rpl msg list`)", t.type_name),
                ));
            }
            let ros = rpl_runtime::dds::ros_topic(&t.topic);
            if self.topics[..i].iter().any(|u| rpl_runtime::dds::ros_topic(&u.topic) == ros) {
                return Err(KeyError::new(format!("topics[{i}].topic"), "listed twice"));
            }
        }
        Ok(())
    }
}

/// What was written for one topic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TopicCount {
    /// Messages written.
    pub written: u64,
    /// Bytes of message data written.
    pub bytes: u64,
}

/// Opens the next file of a split recording (its index: 1, 2, ...).
pub type OpenNext<W> = Box<dyn FnMut(u32) -> std::io::Result<(W, String)> + Send>;

/// Writes an MCAP file (or, with [`McapSink::split`], a sequence of them).
pub struct McapSink<W: Write + Seek> {
    path: String,
    writer: mcap::Writer<W>,
    options: mcap::WriteOptions,
    metadata: BTreeMap<String, String>,
    channels: HashMap<String, u16>,
    /// Channel id -> (schema id, ROS topic, type), to repeat them in the next file.
    registered: BTreeMap<u16, (u16, String, &'static TypeDescription)>,
    sequence: HashMap<u16, u32>,
    counts: BTreeMap<String, TopicCount>,
    names: HashMap<u16, String>,
    split: SplitConfig,
    open_next: Option<OpenNext<W>>,
    /// Index of the current file, its message bytes and first log time.
    file_index: u32,
    file_bytes: u64,
    file_start: Option<u64>,
    files: Vec<String>,
}

impl<W: Write + Seek> McapSink<W> {
    /// Starts a file on `w` (`path` only names it in errors) and writes `metadata` as an
    /// `rpl_recorder` metadata record.
    pub fn new(
        w: W,
        path: &str,
        compression: CompressionKind,
        chunk_size: u64,
        metadata: &BTreeMap<String, String>,
    ) -> Result<Self, RecorderError> {
        let err =
            |e: mcap::McapError| RecorderError::Write { path: path.into(), message: e.to_string() };
        let opts = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("rpl-recorder ", env!("CARGO_PKG_VERSION")))
            .chunk_size(Some(chunk_size))
            .compression(match compression {
                CompressionKind::Zstd => Some(mcap::Compression::Zstd),
                CompressionKind::Lz4 => Some(mcap::Compression::Lz4),
                CompressionKind::None => None,
            });
        let mut writer = mcap::Writer::with_options(w, opts.clone()).map_err(err)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "rpl_recorder".into(),
                metadata: metadata.clone(),
            })
            .map_err(err)?;
        Ok(McapSink {
            path: path.into(),
            writer,
            options: opts,
            metadata: metadata.clone(),
            channels: HashMap::new(),
            registered: BTreeMap::new(),
            sequence: HashMap::new(),
            counts: BTreeMap::new(),
            names: HashMap::new(),
            split: SplitConfig::default(),
            open_next: None,
            file_index: 0,
            file_bytes: 0,
            file_start: None,
            files: vec![path.into()],
        })
    }

    /// Goes on in a new file (from `open_next`) whenever the current one reaches a limit of
    /// `split`.
    pub fn split(mut self, split: SplitConfig, open_next: OpenNext<W>) -> Self {
        self.split = split;
        self.open_next = Some(open_next);
        self
    }

    /// The files written so far (the first is the one given to [`McapSink::new`]).
    pub fn files(&self) -> &[String] {
        &self.files
    }

    /// Finishes the current file and starts the next one with the same schemas, channels
    /// (same ids) and metadata (plus its `split_index`).
    fn rotate(&mut self) -> Result<(), RecorderError> {
        let Some(open) = self.open_next.as_mut() else { return Ok(()) };
        let index = self.file_index + 1;
        let (w, name) = open(index).map_err(|e| RecorderError::Write {
            path: format!("{} (file {index} of the split)", self.path),
            message: e.to_string(),
        })?;
        let mut next =
            mcap::Writer::with_options(w, self.options.clone()).map_err(|e| self.err(e))?;
        let mut meta = self.metadata.clone();
        meta.insert("split_index".into(), index.to_string());
        next.write_metadata(&mcap::records::Metadata {
            name: "rpl_recorder".into(),
            metadata: meta,
        })
        .map_err(|e| self.err(e))?;
        for (id, (schema, topic, ty)) in &self.registered {
            next.add_schema_with_id(
                *schema,
                ty.full_name,
                "ros2msg",
                ty.ros2msg_schema().as_bytes(),
            )
            .map_err(|e| self.err(e))?;
            next.add_channel_with_id(*id, *schema, topic, "cdr", &BTreeMap::new())
                .map_err(|e| self.err(e))?;
        }
        let mut old = std::mem::replace(&mut self.writer, next);
        old.finish().map_err(|e| self.err(e))?;
        old.into_inner().flush().map_err(|e| RecorderError::Write {
            path: self.path.clone(),
            message: e.to_string(),
        })?;
        tracing::info!(file = %name, index, "recording goes on in a new file");
        self.path = name.clone();
        self.files.push(name);
        self.file_index = index;
        self.file_bytes = 0;
        self.file_start = None;
        Ok(())
    }

    fn err(&self, e: mcap::McapError) -> RecorderError {
        RecorderError::Write { path: self.path.clone(), message: e.to_string() }
    }

    /// The channel of `topic` (any spelling; recorded under its ROS 2 name) with type `ty`,
    /// adding its schema and channel records the first time.
    pub fn channel(
        &mut self,
        topic: &str,
        ty: &'static TypeDescription,
    ) -> Result<u16, RecorderError> {
        let ros = rpl_runtime::dds::ros_topic(topic);
        if let Some(id) = self.channels.get(&ros) {
            return Ok(*id);
        }
        let schema = self
            .writer
            .add_schema(ty.full_name, "ros2msg", ty.ros2msg_schema().as_bytes())
            .map_err(|e| self.err(e))?;
        let id = self
            .writer
            .add_channel(schema, &ros, "cdr", &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.registered.insert(id, (schema, ros.clone(), ty));
        self.channels.insert(ros.clone(), id);
        self.names.insert(id, ros.clone());
        self.counts.insert(ros, TopicCount::default());
        Ok(id)
    }

    /// Adds channel `id` for `topic` (any spelling) with type `ty`, for a topic found after
    /// recording started (ids from [`McapSink::next_channel_id`] upwards).
    pub fn channel_with_id(
        &mut self,
        id: u16,
        topic: &str,
        ty: &'static TypeDescription,
    ) -> Result<(), RecorderError> {
        let ros = rpl_runtime::dds::ros_topic(topic);
        let schema = self
            .writer
            .add_schema(ty.full_name, "ros2msg", ty.ros2msg_schema().as_bytes())
            .map_err(|e| self.err(e))?;
        self.writer
            .add_channel_with_id(id, schema, &ros, "cdr", &BTreeMap::new())
            .map_err(|e| self.err(e))?;
        self.registered.insert(id, (schema, ros.clone(), ty));
        self.channels.insert(ros.clone(), id);
        self.names.insert(id, ros.clone());
        self.counts.insert(ros, TopicCount::default());
        Ok(())
    }

    /// The first channel id not in use.
    pub fn next_channel_id(&self) -> u16 {
        self.registered.keys().next_back().map_or(1, |k| k + 1)
    }

    /// Writes one message (CDR with its encapsulation header) on `channel`.
    pub fn write(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), RecorderError> {
        if self.open_next.is_some() && self.file_bytes > 0 {
            let full = self.split.max_bytes > 0
                && self.file_bytes + data.len() as u64 > self.split.max_bytes;
            let long = self.split.max_duration > 0.0
                && self.file_start.is_some_and(|t0| {
                    log_time_ns.saturating_sub(t0) as f64 * 1e-9 >= self.split.max_duration
                });
            if full || long {
                self.rotate()?;
            }
        }
        self.file_bytes += data.len() as u64;
        self.file_start.get_or_insert(log_time_ns);
        let seq = self.sequence.entry(channel).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: publish_time_ns,
        };
        self.writer.write_to_known_channel(&header, data).map_err(|e| self.err(e))?;
        if let Some(c) = self.names.get(&channel).and_then(|n| self.counts.get_mut(n)) {
            c.written += 1;
            c.bytes += data.len() as u64;
        }
        Ok(())
    }

    /// Closes the current chunk and flushes the file, so what was written so far survives a
    /// crash.
    pub fn flush(&mut self) -> Result<(), RecorderError> {
        self.writer.flush().map_err(|e| self.err(e))
    }

    /// Per ROS 2 topic name: what was written.
    pub fn counts(&self) -> &BTreeMap<String, TopicCount> {
        &self.counts
    }

    /// Writes the summary and index and closes the file.
    pub fn finish(mut self) -> Result<BTreeMap<String, TopicCount>, RecorderError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        Ok(self.counts)
    }
}

/// A message for the writer thread.
#[derive(Debug)]
pub struct Record {
    /// Channel from [`McapSink::channel`].
    pub channel: u16,
    /// Receive time (ns; sim time in the sim).
    pub log_time: u64,
    /// Writer's source time (ns).
    pub publish_time: u64,
    /// CDR payload.
    pub data: Vec<u8>,
}

/// Counters shared with the writer thread.
#[derive(Debug, Default)]
pub struct WriterCounts {
    /// Records written.
    pub written: AtomicU64,
    /// Records dropped because the queue was full.
    pub dropped: AtomicU64,
    /// Write errors (the first one is logged; the file may be incomplete).
    pub errors: AtomicU64,
}

/// What the writer thread is sent.
enum Item {
    Record(Record),
    Channel { id: u16, topic: String, ty: &'static TypeDescription },
}

/// The sink on its own thread behind a bounded queue.
pub struct Writer {
    tx: Option<mpsc::SyncSender<Item>>,
    thread: Option<JoinHandle<Result<BTreeMap<String, TopicCount>, RecorderError>>>,
    counts: Arc<WriterCounts>,
}

impl Writer {
    /// Moves `sink` onto a thread; the queue holds `queue` records; chunks are closed at least
    /// every `flush_period`.
    pub fn spawn<W: Write + Seek + Send + 'static>(
        mut sink: McapSink<W>,
        queue: usize,
        flush_period: Duration,
    ) -> Writer {
        let (tx, rx) = mpsc::sync_channel::<Item>(queue);
        let counts = Arc::new(WriterCounts::default());
        let c = counts.clone();
        let thread = std::thread::Builder::new()
            .name("rpl-record-writer".into())
            .spawn(move || {
                let mut last_flush = Instant::now();
                loop {
                    match rx.recv_timeout(flush_period) {
                        Ok(Item::Channel { id, topic, ty }) => {
                            if let Err(e) = sink.channel_with_id(id, &topic, ty) {
                                c.errors.fetch_add(1, Ordering::Relaxed);
                                tracing::error!(error = %e, %topic, "cannot add the channel");
                            }
                        }
                        Ok(Item::Record(r)) => match sink.write(r.channel, r.log_time, r.publish_time, &r.data) {
                            Ok(()) => {
                                c.written.fetch_add(1, Ordering::Relaxed);
                            }
                            Err(e) => {
                                if c.errors.fetch_add(1, Ordering::Relaxed) == 0 {
                                    tracing::error!(error = %e, "recording failed; messages are being lost");
                                }
                            }
                        },
                        Err(mpsc::RecvTimeoutError::Timeout) => {}
                        Err(mpsc::RecvTimeoutError::Disconnected) => break,
                    }
                    if last_flush.elapsed() >= flush_period {
                        last_flush = Instant::now();
                        if let Err(e) = sink.flush() {
                            c.errors.fetch_add(1, Ordering::Relaxed);
                            tracing::error!(error = %e, "flush failed");
                        }
                    }
                }
                sink.finish()
            })
            .ok();
        Writer { tx: Some(tx), thread, counts }
    }

    /// Adds channel `id` (see [`McapSink::channel_with_id`]) before the records that use it.
    /// Waits for room in the queue: channels are added rarely and must not be lost.
    pub fn add_channel(&self, id: u16, topic: &str, ty: &'static TypeDescription) -> bool {
        self.tx
            .as_ref()
            .is_some_and(|tx| tx.send(Item::Channel { id, topic: topic.into(), ty }).is_ok())
    }

    /// Queues a record; a full queue drops it (counted). Never blocks.
    pub fn push(&self, r: Record) -> bool {
        let ok = self.tx.as_ref().is_some_and(|tx| tx.try_send(Item::Record(r)).is_ok());
        if !ok {
            self.counts.dropped.fetch_add(1, Ordering::Relaxed);
        }
        ok
    }

    /// The counters.
    pub fn counts(&self) -> &WriterCounts {
        &self.counts
    }

    /// Writes what is queued, finishes the file and returns what was written per topic.
    pub fn finish(mut self) -> Result<BTreeMap<String, TopicCount>, RecorderError> {
        self.tx.take();
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) | None => Err(RecorderError::Write {
                path: String::new(),
                message: "the writer thread died".into(),
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use rpl_msgs::{RosMessage, rpl_msgs::BridgeStatus, unitree_hg::LowState};

    use super::*;

    #[test]
    fn a_file_holds_schemas_channels_and_messages() {
        let mut meta = BTreeMap::new();
        meta.insert("policy".to_string(), "falcon".to_string());
        let mut sink =
            McapSink::new(Cursor::new(Vec::new()), "mem", CompressionKind::Zstd, 4096, &meta)
                .expect("sink");
        let ls = sink.channel("rt/lowstate", LowState::TYPE).expect("channel");
        assert_eq!(
            sink.channel("/lowstate", LowState::TYPE).expect("same"),
            ls,
            "one channel per ROS name"
        );
        let st = sink.channel("/rpl/bridge/status", BridgeStatus::TYPE).expect("channel");
        let msg =
            rpl_runtime::cdr::encode(&LowState { tick: 7, ..LowState::default() }).expect("cdr");
        for k in 0..100u64 {
            sink.write(ls, k * 2_000_000, k * 2_000_000 + 5, &msg).expect("write");
        }
        sink.write(st, 1, 1, &rpl_runtime::cdr::encode(&BridgeStatus::default()).expect("cdr"))
            .expect("write");
        assert_eq!(sink.counts()["/lowstate"].written, 100);
        let counts = sink.finish().expect("finish");
        assert_eq!(counts["/rpl/bridge/status"].written, 1);
    }

    #[test]
    fn the_writer_thread_drops_and_counts_when_its_queue_is_full() {
        let sink = McapSink::new(
            Cursor::new(Vec::new()),
            "mem",
            CompressionKind::None,
            4096,
            &BTreeMap::new(),
        )
        .expect("sink");
        // A queue of 1 and a burst of 1000: most are dropped, none block, all are accounted for.
        let w = Writer::spawn(sink, 1, Duration::from_millis(10));
        let mut pushed = 0;
        for k in 0..1000u64 {
            pushed += u64::from(w.push(Record {
                channel: 1,
                log_time: k,
                publish_time: k,
                data: vec![0; 8],
            }));
        }
        let dropped = w.counts().dropped.load(Ordering::Relaxed);
        assert_eq!(pushed + dropped, 1000);
        assert!(dropped > 0, "a queue of one cannot take a burst");
        // Channel 1 was never added: the writes fail and are counted, the thread survives.
        let _ = w.finish();
    }

    /// A file in memory that outlives the sink's writer.
    #[derive(Clone, Default)]
    struct MemFile(Arc<std::sync::Mutex<Cursor<Vec<u8>>>>);

    impl Write for MemFile {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().expect("lock").write(b)
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    impl Seek for MemFile {
        fn seek(&mut self, p: std::io::SeekFrom) -> std::io::Result<u64> {
            self.0.lock().expect("lock").seek(p)
        }
    }

    #[test]
    fn a_split_recording_is_a_sequence_of_complete_files() {
        let files: Arc<std::sync::Mutex<Vec<MemFile>>> = Arc::default();
        let first = MemFile::default();
        files.lock().expect("lock").push(first.clone());
        let mut meta = BTreeMap::new();
        meta.insert("policy".to_string(), "falcon".to_string());
        let f = files.clone();
        let mut sink = McapSink::new(first, "rec.mcap", CompressionKind::Zstd, 4096, &meta)
            .expect("sink")
            .split(
                SplitConfig { max_bytes: 0, max_duration: 1.0 },
                Box::new(move |i| {
                    let m = MemFile::default();
                    f.lock().expect("lock").push(m.clone());
                    Ok((m, format!("rec_{i}.mcap")))
                }),
            );
        let ls = sink.channel("rt/lowstate", LowState::TYPE).expect("channel");
        let st = sink.channel("/rpl/bridge/status", BridgeStatus::TYPE).expect("channel");
        // 2.5 s of LowState at 100 Hz, one status at the start: three files of 1 s.
        for k in 0..250u32 {
            let t = u64::from(k) * 10_000_000;
            let m = rpl_runtime::cdr::encode(&LowState { tick: k, ..LowState::default() })
                .expect("cdr");
            sink.write(ls, t, t, &m).expect("write");
            if k == 0 {
                let b = rpl_runtime::cdr::encode(&BridgeStatus::default()).expect("cdr");
                sink.write(st, t, t, &b).expect("write");
            }
        }
        assert_eq!(sink.files(), ["rec.mcap", "rec_1.mcap", "rec_2.mcap"]);
        let counts = sink.finish().expect("finish");
        assert_eq!(counts["/lowstate"].written, 250, "counted over all files");
        let files = files.lock().expect("lock");
        let mut ticks = Vec::new();
        for (i, f) in files.iter().enumerate() {
            let bytes = f.0.lock().expect("lock").get_ref().clone();
            let summary = mcap::Summary::read(&bytes).expect("ok").expect("each file is complete");
            let index = summary.metadata_indexes.first().expect("metadata");
            let m = mcap::read::metadata(&bytes, index).expect("metadata");
            assert_eq!(m.metadata["policy"], "falcon");
            assert_eq!(
                m.metadata.get("split_index").map(String::as_str),
                (i > 0).then(|| i.to_string()).as_deref()
            );
            let mut n = 0;
            for msg in mcap::MessageStream::new(&bytes).expect("stream") {
                let msg = msg.expect("message");
                if msg.channel.topic == "/lowstate" {
                    let s: LowState = rpl_runtime::cdr::decode(&msg.data).expect("decodes");
                    ticks.push(s.tick);
                    n += 1;
                }
            }
            assert_eq!(n, if i < 2 { 100 } else { 50 }, "file {i}");
        }
        assert_eq!(ticks, (0..250).collect::<Vec<_>>(), "nothing lost or repeated at the seams");
    }

    #[test]
    fn config_errors_name_the_key() {
        let cfg: RecorderConfig = serde_yaml_ng::from_str(
            "topics: [{topic: rt/lowstate, type: unitree_hg/msg/LowState}, {topic: /x, type: nope/msg/X}]",
        )
        .expect("yaml");
        assert_eq!(cfg.validate().expect_err("bad type").key, "topics[1].type");
        let cfg: RecorderConfig = serde_yaml_ng::from_str(
            "topics: [{topic: rt/lowstate, type: unitree_hg/msg/LowState}, {topic: /lowstate, type: unitree_hg/msg/LowState}]",
        )
        .expect("yaml");
        assert_eq!(cfg.validate().expect_err("twice").key, "topics[1].topic");
        let cfg: RecorderConfig = serde_yaml_ng::from_str(
            "topics: [{topic: rt/lowstate, type: unitree_hg/msg/LowState}]\nsplit: {max_duration: -1}",
        )
        .expect("yaml");
        assert_eq!(cfg.validate().expect_err("negative").key, "split.max_duration");
    }
}
