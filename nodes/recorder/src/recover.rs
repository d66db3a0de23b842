//! Recovering a cut recording: a file whose writer was killed (SIGKILL, power loss) has no
//! summary, index or footer, and may end inside a chunk. [`recover`] reads it from the start,
//! keeps every record of every complete chunk (a chunk cut short is dropped whole), and writes a
//! new, complete and indexed MCAP with the same profile, schemas, channels (same ids), messages
//! (same sequence numbers and times), metadata and attachments.

use std::{
    collections::{BTreeMap, HashMap},
    io::{Seek, Write},
};

use mcap::{read::ChunkReader, read::LinearReader, records::Record};

use crate::{CompressionKind, RecorderError};

/// What [`recover`] found and wrote.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Recovered {
    /// The input was complete (it had its data end record): nothing was lost.
    pub complete: bool,
    /// Why reading stopped before the end, for a cut file (e.g. "unexpected end of file").
    pub stopped: Option<String>,
    /// Messages written, per topic.
    pub messages: BTreeMap<String, u64>,
    /// Complete chunks read.
    pub chunks: u64,
}

impl Recovered {
    /// Messages written, all topics.
    pub fn total(&self) -> u64 {
        self.messages.values().sum()
    }
}

struct Rewriter<W: Write + Seek> {
    out: mcap::Writer<W>,
    name: String,
    /// Channel id -> topic, for the counts.
    topics: HashMap<u16, String>,
    found: Recovered,
}

impl<W: Write + Seek> Rewriter<W> {
    fn err(&self, e: mcap::McapError) -> RecorderError {
        RecorderError::Write { path: self.name.clone(), message: e.to_string() }
    }

    /// Copies one data-section record. Returns false at the data end.
    fn record(&mut self, r: Record<'_>) -> Result<bool, RecorderError> {
        match r {
            Record::Schema { header, data } => {
                self.out
                    .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                    .map_err(|e| self.err(e))?;
            }
            // Chunks repeat their channels: the first definition is kept.
            Record::Channel(c) if !self.topics.contains_key(&c.id) => {
                self.out
                    .add_channel_with_id(
                        c.id,
                        c.schema_id,
                        &c.topic,
                        &c.message_encoding,
                        &c.metadata,
                    )
                    .map_err(|e| self.err(e))?;
                self.topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                let Some(topic) = self.topics.get(&header.channel_id) else {
                    return Err(RecorderError::Write {
                        path: self.name.clone(),
                        message: format!(
                            "a message on channel {} comes before its channel record",
                            header.channel_id
                        ),
                    });
                };
                *self.found.messages.entry(topic.clone()).or_default() += 1;
                self.out.write_to_known_channel(&header, &data).map_err(|e| self.err(e))?;
            }
            Record::Metadata(m) => self.out.write_metadata(&m).map_err(|e| self.err(e))?,
            Record::Attachment { header, data, .. } => {
                let a = mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                };
                self.out.attach(&a).map_err(|e| self.err(e))?;
            }
            Record::DataEnd(_) | Record::Footer(_) => return Ok(false),
            // Indexes and statistics are rebuilt by the writer; headers handled by the caller.
            _ => {}
        }
        Ok(true)
    }
}

/// Rewrites the MCAP bytes `input` (complete or cut) into `out` (`out_name` names it in errors),
/// compressed with `compression` in chunks of `chunk_size` bytes.
pub fn recover<W: Write + Seek>(
    input: &[u8],
    out: W,
    out_name: &str,
    compression: CompressionKind,
    chunk_size: u64,
) -> Result<Recovered, RecorderError> {
    let bad = |message: String| RecorderError::Write { path: out_name.into(), message };
    let mut records =
        LinearReader::new_with_options(input, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|e| bad(format!("not an MCAP file: {e}")))?;
    let header = match records.next() {
        Some(Ok(Record::Header(h))) => h,
        Some(Ok(other)) => {
            return Err(bad(format!("starts with opcode {:#x}, not a header", other.opcode())));
        }
        Some(Err(e)) => return Err(bad(format!("not an MCAP file: {e}"))),
        None => return Err(bad("empty file".into())),
    };
    let opts = mcap::WriteOptions::new()
        .profile(header.profile.clone())
        .library(concat!("rpl-recorder ", env!("CARGO_PKG_VERSION"), " (recovered)"))
        .chunk_size(Some(chunk_size))
        .compression(match compression {
            CompressionKind::Zstd => Some(mcap::Compression::Zstd),
            CompressionKind::Lz4 => Some(mcap::Compression::Lz4),
            CompressionKind::None => None,
        });
    let out = mcap::Writer::with_options(out, opts).map_err(|e| bad(e.to_string()))?;
    let mut w = Rewriter {
        out,
        name: out_name.into(),
        topics: HashMap::new(),
        found: Recovered::default(),
    };
    'file: for r in records {
        match r {
            Ok(Record::Chunk { header, data }) => {
                // The chunk is whole (the reader only yields complete records): unpack it.
                let inner = ChunkReader::new(header, &data).map_err(|e| bad(e.to_string()));
                let mut batch = Vec::new();
                for r in inner? {
                    match r {
                        Ok(r) => batch.push(r.into_owned()),
                        Err(e) => {
                            w.found.stopped = Some(format!("a damaged chunk: {e}"));
                            break 'file;
                        }
                    }
                }
                w.found.chunks += 1;
                for r in batch {
                    w.record(r)?;
                }
            }
            Ok(r) => {
                if !w.record(r)? {
                    w.found.complete = true;
                    break;
                }
            }
            Err(e) => {
                w.found.stopped = Some(e.to_string());
                break;
            }
        }
    }
    w.out.finish().map_err(|e| bad(e.to_string()))?;
    Ok(w.found)
}

#[cfg(test)]
mod tests {
    use std::io::Cursor;

    use rpl_msgs::{RosMessage, unitree_hg::LowState};

    use super::*;
    use crate::McapSink;

    fn lowstate(tick: u32) -> Vec<u8> {
        rpl_runtime::cdr::encode(&LowState { tick, ..LowState::default() }).expect("cdr")
    }

    /// A recording on disk written in three flushed batches of 50, 30 and 20 messages: the
    /// file's bytes after each flush (what a crash at that moment would leave) and at the end.
    fn recording(name: &str) -> (Vec<Vec<u8>>, Vec<u8>) {
        let path =
            std::env::temp_dir().join(format!("rpl-recover-{}-{name}.mcap", std::process::id()));
        let mut meta = BTreeMap::new();
        meta.insert("policy".to_string(), "falcon".to_string());
        let file = std::fs::File::create(&path).expect("file");
        let mut sink =
            McapSink::new(file, "t", CompressionKind::Zstd, 1 << 20, &meta).expect("sink");
        let ch = sink.channel("rt/lowstate", LowState::TYPE).expect("channel");
        let mut snapshots = Vec::new();
        let mut tick = 0;
        for batch in [50, 30, 20] {
            for _ in 0..batch {
                tick += 1;
                sink.write(ch, u64::from(tick) * 1000, u64::from(tick), &lowstate(tick))
                    .expect("write");
            }
            sink.flush().expect("flush");
            snapshots.push(std::fs::read(&path).expect("read"));
        }
        sink.finish().expect("finish");
        let done = std::fs::read(&path).expect("read");
        let _ = std::fs::remove_file(&path);
        (snapshots, done)
    }

    fn rewrite(input: &[u8]) -> (Recovered, Vec<u8>) {
        let mut out = Cursor::new(Vec::new());
        let r = recover(input, &mut out, "mem", CompressionKind::Zstd, 1 << 20).expect("recover");
        (r, out.into_inner())
    }

    /// Ticks of the messages in a complete, indexed file (the summary must be there).
    fn ticks(file: &[u8]) -> Vec<u32> {
        let summary = mcap::Summary::read(file).expect("summary").expect("a summary section");
        assert!(!summary.chunk_indexes.is_empty(), "indexed");
        mcap::MessageStream::new(file)
            .expect("stream")
            .map(|m| {
                let m = m.expect("message");
                assert_eq!(m.channel.topic, "/lowstate");
                assert_eq!(
                    m.channel.schema.as_ref().expect("schema").name,
                    "unitree_hg/msg/LowState"
                );
                let s: LowState = rpl_runtime::cdr::decode(&m.data).expect("decodes");
                assert_eq!(m.publish_time, u64::from(s.tick));
                s.tick
            })
            .collect()
    }

    #[test]
    fn a_file_cut_inside_a_chunk_keeps_every_complete_chunk() {
        let (snap, _) = recording("cut");
        // Killed while the third batch's chunk was half written: the bytes after the second
        // flush start with that chunk's record (opcode 0x06, then its length).
        let at = snap[1].len();
        assert_eq!(snap[2][at], 0x06, "a chunk record follows");
        let len = u64::from_le_bytes(snap[2][at + 1..at + 9].try_into().expect("8 bytes"));
        let cut = &snap[2][..at + 9 + usize::try_from(len / 2).expect("small")];
        assert!(
            mcap::Summary::read(cut).is_err() || mcap::Summary::read(cut).ok().flatten().is_none()
        );
        let (r, out) = rewrite(cut);
        assert!(!r.complete && r.stopped.is_some(), "{r:?}");
        assert_eq!(r.total(), 80, "{r:?}");
        assert_eq!(ticks(&out), (1..=80).collect::<Vec<_>>());
        // The metadata survives.
        let summary = mcap::Summary::read(&out).expect("ok").expect("summary");
        let index = summary.metadata_indexes.first().expect("a metadata record");
        let m = mcap::read::metadata(&out, index).expect("metadata");
        assert_eq!((m.name.as_str(), m.metadata["policy"].as_str()), ("rpl_recorder", "falcon"));
    }

    #[test]
    fn a_file_cut_between_chunks_loses_nothing_written() {
        let (snap, _) = recording("between");
        for (k, n) in [(0, 50), (1, 80), (2, 100)] {
            let (r, out) = rewrite(&snap[k]);
            assert!(!r.complete, "no summary yet");
            assert_eq!(ticks(&out).len(), n);
        }
    }

    #[test]
    fn a_complete_file_is_rewritten_whole() {
        let (_, done) = recording("whole");
        let (r, out) = rewrite(&done);
        assert!(r.complete && r.stopped.is_none(), "{r:?}");
        assert_eq!(r.messages["/lowstate"], 100);
        assert_eq!(ticks(&out), ticks(&done));
    }

    #[test]
    fn what_is_not_mcap_is_an_error() {
        let mut out = Cursor::new(Vec::new());
        let e = recover(b"hello, world", &mut out, "x.mcap", CompressionKind::Zstd, 4096)
            .expect_err("not mcap");
        assert!(
            e.to_string().contains("not an MCAP file") || e.to_string().contains("x.mcap"),
            "{e}"
        );
    }
}
