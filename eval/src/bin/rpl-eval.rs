//! `rpl-eval`: runs a sweep (see the crate docs) and writes `results.jsonl` (one row per
//! episode, streamed; a rerun skips the episodes already there), the episodes' scenario files,
//! `report.md`, `summary.json` (the report's numbers) and `plots/` (success against level per
//! family, a line per policy) into `--out`; `rpl-eval compare`
//! puts the policies of several results files side by side. Episodes run in worker processes (`rpl-eval worker`: episodes
//! as JSON lines on stdin, rows on stdout), as many as cores by default; `--workers 1` runs them
//! in this process; `--ray ADDRESS` (`auto` or HOST:PORT) sends them to a Ray cluster through
//! the thin Python driver `eval/ray/rpl_eval_ray.py` (Ray tasks that call the same worker), with
//! the same rows.

use std::{
    collections::{BTreeMap, VecDeque},
    io::{BufRead, BufReader, IsTerminal, Write},
    path::{Path, PathBuf},
    process::{Command, Stdio},
    sync::{Arc, Mutex, mpsc},
    thread::JoinHandle,
    time::Instant,
};

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use rpl_eval::{Episode, Results, Row, Sweep, report, run_episode, summary};

#[derive(Parser)]
#[command(name = "rpl-eval", version, about = "sim-to-sim evaluation sweeps")]
struct Args {
    #[command(subcommand)]
    command: Option<Sub>,
    /// Sweep file (YAML, `sweep:`), or a name in config/eval.
    #[arg(long)]
    sweep: Option<String>,
    /// Output folder: results.jsonl, scenarios/, report.md, summary.json.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Worker processes (default: the cores).
    #[arg(long, conflicts_with = "ray")]
    workers: Option<usize>,
    /// Run the episodes on a Ray cluster (`auto`: the one `ray start` made on this machine, or
    /// HOST:PORT), one CPU each; needs `ray` in the Python of `$RPL_VENV` (else `python3`).
    #[arg(long)]
    ray: Option<String>,
    /// Override a sweep key, e.g. `--set sweep.seeds=2` (repeatable).
    #[arg(long = "set")]
    sets: Vec<String>,
    /// Evaluate this policy config (a file, or a name in config/policies) in each profile's
    /// node `policy` instead of its own (repeatable; sets `sweep.policies`).
    #[arg(long = "policy")]
    policies: Vec<String>,
}

#[derive(Subcommand)]
enum Sub {
    /// Runs the episodes read from stdin (JSON lines), printing a row for each.
    Worker {
        /// The output folder (the scenario files go into its `scenarios/`).
        #[arg(long)]
        out: PathBuf,
        /// Git revision to record.
        #[arg(long)]
        revision: String,
    },
    /// Puts the policies of several sweeps side by side: reads their results (a results.jsonl
    /// or the folder holding one), prints the comparison and writes it to `--out` with its
    /// JSON summary.
    Compare {
        /// Results files or sweep output folders.
        #[arg(required = true)]
        results: Vec<PathBuf>,
        /// Folder for compare.md and compare.json.
        #[arg(long)]
        out: Option<PathBuf>,
        /// The comparison's title.
        #[arg(long, default_value = "comparison")]
        title: String,
    },
}

/// Reads the rows of each results file (or folder with a results.jsonl); the same episode in
/// two files is an error (its rows would count twice).
fn compare(results: &[PathBuf], out: Option<&Path>, title: &str) -> anyhow::Result<()> {
    let mut rows: Vec<Row> = Vec::new();
    let mut seen: BTreeMap<String, PathBuf> = BTreeMap::new();
    for p in results {
        let file = if p.is_dir() { p.join("results.jsonl") } else { p.clone() };
        if !file.is_file() {
            bail!("{}: no results file", file.display());
        }
        let text = std::fs::read_to_string(&file)
            .with_context(|| format!("reading {}", file.display()))?;
        for (i, line) in text.lines().enumerate() {
            let row: Row = serde_json::from_str(line)
                .with_context(|| format!("{}: line {}: not a result row", file.display(), i + 1))?;
            if let Some(other) = seen.insert(row.id.clone(), file.clone()) {
                bail!("episode {} is in both {} and {}", row.id, other.display(), file.display());
            }
            rows.push(row);
        }
    }
    let md = rpl_eval::compare(title, &rows);
    if let Some(out) = out {
        std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
        std::fs::write(out.join("compare.md"), &md)?;
        let sum = summary(title, &rows);
        std::fs::write(out.join("compare.json"), serde_json::to_string_pretty(&sum)? + "\n")?;
        plots(&sum, &out.join("plots"));
    }
    print!("{md}");
    Ok(())
}

/// Draws the success plots into `dir`, saying where; a missing font skips them with the reason
/// (the results and the report are written either way).
fn plots(sum: &rpl_eval::Summary, dir: &Path) {
    match rpl_eval::plot::success_plots(sum, dir) {
        Ok(files) if !files.is_empty() => {
            eprintln!("rpl-eval: {} plot(s) in {}", files.len(), dir.display());
        }
        Ok(_) => {}
        Err(e) => eprintln!("rpl-eval: plots skipped: {e}"),
    }
}

fn revision() -> String {
    let root = std::env::var_os("RPL_ROOT").map(PathBuf::from);
    let mut cmd = Command::new("git");
    if let Some(r) = &root {
        cmd.arg("-C").arg(r);
    }
    cmd.args(["rev-parse", "--short=12", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map_or("unknown".into(), |o| String::from_utf8_lossy(&o.stdout).trim().to_string())
}

fn worker(out: &Path, revision: &str) -> anyhow::Result<()> {
    let stdout = std::io::stdout();
    for line in std::io::stdin().lock().lines() {
        let ep: Episode = serde_json::from_str(&line?).context("an episode on stdin")?;
        let row = run_episode(&ep, out, revision)?;
        let mut o = stdout.lock();
        writeln!(o, "{}", serde_json::to_string(&row)?)?;
        o.flush()?;
    }
    Ok(())
}

/// Runs `todo` on `workers` worker processes (or in this process for one), sending each row
/// (or error) to `tx`.
fn on_workers(
    workers: usize,
    todo: VecDeque<Episode>,
    out: &Path,
    revision: &str,
    tx: mpsc::Sender<anyhow::Result<Row>>,
) -> anyhow::Result<Vec<JoinHandle<()>>> {
    let queue = Arc::new(Mutex::new(todo));
    let mut handles = Vec::new();
    if workers == 1 {
        let (q, dir, rev) = (queue.clone(), out.to_path_buf(), revision.to_string());
        handles.push(std::thread::spawn(move || {
            while let Some(ep) = q.lock().ok().and_then(|mut q| q.pop_front()) {
                let r = run_episode(&ep, &dir, &rev).map_err(anyhow::Error::from);
                if tx.send(r).is_err() {
                    break;
                }
            }
        }));
        return Ok(handles);
    }
    let exe = std::env::current_exe()?;
    for _ in 0..workers {
        let mut child = Command::new(&exe)
            .arg("worker")
            .arg("--out")
            .arg(out)
            .arg("--revision")
            .arg(revision)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .context("starting a worker")?;
        let (q, tx) = (queue.clone(), tx.clone());
        handles.push(std::thread::spawn(move || {
            let (Some(mut stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
                return;
            };
            let mut lines = BufReader::new(stdout).lines();
            while let Some(ep) = q.lock().ok().and_then(|mut q| q.pop_front()) {
                let sent = serde_json::to_string(&ep)
                    .map_err(anyhow::Error::from)
                    .and_then(|j| writeln!(stdin, "{j}").map_err(anyhow::Error::from));
                let r = sent.and_then(|()| match lines.next() {
                    Some(Ok(l)) => serde_json::from_str::<Row>(&l).map_err(anyhow::Error::from),
                    Some(Err(e)) => Err(e.into()),
                    None => Err(anyhow::anyhow!("episode {}: the worker exited", ep.id())),
                });
                let failed = r.is_err();
                if tx.send(r).is_err() || failed {
                    break;
                }
            }
            drop(stdin);
            let _ = child.wait();
        }));
    }
    Ok(handles)
}

/// The Python that runs the Ray driver: `$RPL_VENV/bin/python` (launch_scripts/setup.sh's
/// venv, which has `ray`), else `python3`.
fn python() -> PathBuf {
    std::env::var_os("RPL_VENV")
        .map(|v| PathBuf::from(v).join("bin/python"))
        .filter(|p| p.is_file())
        .unwrap_or_else(|| PathBuf::from("python3"))
}

/// Runs `todo` on the Ray cluster at `address` through `eval/ray/rpl_eval_ray.py`: all episodes
/// go to the driver's stdin, rows come back as their tasks finish. Episodes the driver returned
/// no row for are reported as one error (a rerun retries them).
fn on_ray(
    address: &str,
    todo: Vec<Episode>,
    out: &Path,
    revision: &str,
    tx: mpsc::Sender<anyhow::Result<Row>>,
) -> anyhow::Result<Vec<JoinHandle<()>>> {
    if todo.is_empty() {
        return Ok(Vec::new());
    }
    let root = rpl_launch::profile::config_root().join("..");
    let script = root.join("eval/ray/rpl_eval_ray.py");
    let python = python();
    let mut child = Command::new(&python)
        .arg(&script)
        .args(["--address", address, "--revision", revision])
        .arg("--worker-bin")
        .arg(std::env::current_exe()?)
        .arg("--out")
        .arg(std::path::absolute(out)?)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {} with {}", script.display(), python.display()))?;
    let (Some(mut stdin), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else {
        bail!("the Ray driver's pipes");
    };
    let mut waiting: BTreeMap<String, Episode> = todo.iter().map(|e| (e.id(), e.clone())).collect();
    let feeder = std::thread::spawn(move || {
        for ep in &todo {
            let line = serde_json::to_string(ep).expect("an episode is JSON");
            if writeln!(stdin, "{line}").is_err() {
                break;
            }
        }
    });
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let r = line.map_err(anyhow::Error::from).and_then(|l| {
                let row: Row = serde_json::from_str(&l).context("a row from the Ray driver")?;
                match waiting.remove(&row.id) {
                    Some(ep) if ep == row.episode => Ok(row),
                    _ => Err(anyhow::anyhow!("the Ray driver returned episode {} unasked", row.id)),
                }
            });
            if tx.send(r).is_err() {
                break;
            }
        }
        let status = child.wait();
        if !waiting.is_empty() {
            let _ = tx.send(Err(anyhow::anyhow!(
                "{} episode(s) got no row from Ray (the driver ended: {})",
                waiting.len(),
                status.map_or_else(|e| e.to_string(), |s| s.to_string())
            )));
        }
    });
    Ok(vec![feeder, reader])
}

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    rpl_runtime::logging::init(rpl_runtime::logging::LogFormat::Text, Some("warn"));
    match &args.command {
        Some(Sub::Worker { out, revision }) => return worker(out, revision),
        Some(Sub::Compare { results, out, title }) => {
            return compare(results, out.as_deref(), title);
        }
        None => {}
    }
    let (Some(sweep), Some(out)) = (&args.sweep, &args.out) else {
        bail!("--sweep and --out are required");
    };
    let path = rpl_launch::profile::resolve(sweep, "eval")?;
    let mut sweep = Sweep::load(&path, &args.sets)?;
    if !args.policies.is_empty() {
        sweep.policies = args.policies.clone();
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut results = Results::open(&out.join("results.jsonl"))?;
    let all = sweep.episodes();
    let todo: VecDeque<Episode> =
        all.iter().filter(|e| !results.is_done(&e.id())).cloned().collect();
    let revision = revision();
    let started = Instant::now();
    let total = todo.len();
    let (tx, rx) = mpsc::channel::<anyhow::Result<Row>>();
    let handles = match &args.ray {
        Some(address) => {
            eprintln!(
                "rpl-eval: {}: {} episodes, {} done, {total} to run on Ray ({address})",
                sweep.name,
                all.len(),
                all.len() - total
            );
            on_ray(address, todo.into(), out, &revision, tx)?
        }
        None => {
            let workers = args
                .workers
                .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()))
                .clamp(1, total.max(1));
            eprintln!(
                "rpl-eval: {}: {} episodes, {} done, {total} to run on {workers} worker(s)",
                sweep.name,
                all.len(),
                all.len() - total
            );
            on_workers(workers, todo, out, &revision, tx)?
        }
    };
    let (mut done, mut ok) = (0usize, 0usize);
    let tty = std::io::stderr().is_terminal();
    let mut first_error = None;
    for r in rx {
        match r {
            Ok(row) if row.id != row.episode.id() => {
                let e = anyhow::anyhow!("a row whose id {} is not its episode's", row.id);
                eprintln!("rpl-eval: {e}");
                first_error.get_or_insert(e);
            }
            Ok(row) => {
                done += 1;
                ok += usize::from(row.success);
                let e = &row.episode;
                let eta = started.elapsed().as_secs_f64() / done as f64 * (total - done) as f64;
                let what = format!(
                    "{} {} level {} seed {} {}: {:?}",
                    e.label(),
                    e.family,
                    e.level,
                    e.seed,
                    e.direction.name(),
                    row.outcome
                );
                if tty {
                    // One line that redraws: a bar, the counts, ETA and the last episode.
                    let bar: String =
                        (0..30).map(|i| if i * total < 30 * done { '#' } else { '-' }).collect();
                    eprint!(
                        "\r\x1b[2K[{bar}] {done}/{total}, success {ok}/{done} ({:.0} %), ETA {eta:.0} s | {what}",
                        100.0 * ok as f64 / done as f64
                    );
                } else {
                    eprintln!(
                        "[{done}/{total}] {what} ({}) | success {ok}/{done}, ETA {eta:.0} s",
                        row.reason
                    );
                }
                results.push(row)?;
            }
            Err(e) => {
                eprintln!("rpl-eval: {e:#}");
                first_error.get_or_insert(e);
            }
        }
    }
    if tty && done > 0 {
        eprintln!();
    }
    for h in handles {
        let _ = h.join();
    }
    let md = report(&sweep.name, results.rows());
    std::fs::write(out.join("report.md"), &md)?;
    let sum = summary(&sweep.name, results.rows());
    std::fs::write(out.join("summary.json"), serde_json::to_string_pretty(&sum)? + "\n")?;
    plots(&sum, &out.join("plots"));
    print!("{md}");
    eprintln!(
        "rpl-eval: {done} episodes in {:.1} s wall; results in {}",
        started.elapsed().as_secs_f64(),
        out.join("results.jsonl").display()
    );
    match first_error {
        Some(e) => Err(e.context("some episodes did not run (a rerun retries them)")),
        None => Ok(()),
    }
}
