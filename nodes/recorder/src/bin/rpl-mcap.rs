//! `rpl-mcap`: tools for recordings. `recover` rewrites a file cut by a crash into a complete,
//! indexed MCAP; `info` prints what a file holds.

use std::path::PathBuf;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use rpl_recorder::{CompressionKind, recover::recover};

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
    /// Topics, types, message counts and time span of a complete file.
    Info {
        /// The file.
        file: PathBuf,
    },
}

fn main() -> anyhow::Result<()> {
    match Args::parse().cmd {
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
