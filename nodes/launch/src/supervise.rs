//! Child processes of a run: spawn with logs to files, notice exits, stop them in order
//! (SIGTERM, then SIGKILL after a grace period). On Linux every child is also told to receive
//! SIGTERM if the launcher itself dies, so a killed launcher leaves no orphans.

use std::{
    fs::File,
    path::{Path, PathBuf},
    process::{Child, Command, ExitStatus, Stdio},
    time::{Duration, Instant},
};

use crate::{LaunchError, profile::NodeCommand};

/// A running (or ended) node process.
#[derive(Debug)]
pub struct Proc {
    /// Short name.
    pub name: String,
    /// Its log file (stdout and stderr).
    pub log: PathBuf,
    child: Child,
    status: Option<ExitStatus>,
}

impl Proc {
    /// Starts `cmd` with executable `exe`, output to `log`.
    pub fn spawn(cmd: &NodeCommand, exe: &Path, log: &Path) -> Result<Proc, LaunchError> {
        let io = |e| LaunchError::Io { path: log.to_path_buf(), source: e };
        let out = File::create(log).map_err(io)?;
        let err = out.try_clone().map_err(io)?;
        let mut c = Command::new(exe);
        c.args(&cmd.args).stdin(Stdio::null()).stdout(out).stderr(err);
        // Its own process group: a Ctrl-C on the terminal reaches the launcher only, which then
        // stops the nodes in order.
        std::os::unix::process::CommandExt::process_group(&mut c, 0);
        sys::prepare_child(&mut c, cmd.nice);
        let child = c.spawn().map_err(|e| LaunchError::Spawn {
            node: cmd.name.clone(),
            exe: exe.to_path_buf(),
            source: e,
        })?;
        Ok(Proc { name: cmd.name.clone(), log: log.to_path_buf(), child, status: None })
    }

    /// Process id.
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// The exit status, once it has ended (checks without blocking).
    pub fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self.child.try_wait().ok().flatten();
        }
        self.status
    }

    /// Asks it to stop (SIGTERM).
    pub fn terminate(&mut self) {
        if self.poll().is_none() {
            sys::sigterm(self.child.id());
        }
    }

    /// Kills it (SIGKILL) and reaps it.
    pub fn kill(&mut self) {
        if self.poll().is_none() {
            let _ = self.child.kill();
            self.status = self.child.wait().ok();
        }
    }

    /// The last `n` lines of its log.
    pub fn log_tail(&self, n: usize) -> String {
        tail(&self.log, n)
    }

    /// Why it failed, from its log: the error a `main` returned (`Error: ...` and its causes,
    /// without a backtrace), else the last `n` lines.
    pub fn log_error(&self, n: usize) -> String {
        let text = std::fs::read(&self.log)
            .map(|b| String::from_utf8_lossy(&b).into_owned())
            .unwrap_or_default();
        error_excerpt(&text, n)
    }
}

/// Stops `procs` in the given order: SIGTERM to each, wait up to `grace` for it, SIGKILL if it
/// is still there. Returns what became of each.
pub fn stop_all<'a>(procs: impl IntoIterator<Item = &'a mut Proc>, grace: Duration) -> Vec<String> {
    let mut out = Vec::new();
    for p in procs {
        if p.poll().is_some() {
            continue;
        }
        p.terminate();
        let deadline = Instant::now() + grace;
        while p.poll().is_none() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        if p.poll().is_none() {
            p.kill();
            out.push(format!("{} did not stop in {:.1} s: killed", p.name, grace.as_secs_f64()));
        }
    }
    out
}

/// "exited with status 1", "killed by signal 9 (SIGKILL)".
pub fn describe(status: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with status {c}"),
        (None, Some(s)) => format!("killed by signal {s} ({})", signal_name(s)),
        _ => "ended".into(),
    }
}

fn signal_name(s: i32) -> &'static str {
    match s {
        1 => "SIGHUP",
        2 => "SIGINT",
        6 => "SIGABRT",
        9 => "SIGKILL",
        11 => "SIGSEGV",
        15 => "SIGTERM",
        _ => "signal",
    }
}

/// The last `n` lines of a text file ("" if unreadable).
pub fn tail(path: &Path, n: usize) -> String {
    let text =
        std::fs::read(path).map(|b| String::from_utf8_lossy(&b).into_owned()).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// The `Error: ...` block of an anyhow `main` (up to its backtrace), else the last `n` lines.
pub fn error_excerpt(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    if let Some(start) = lines.iter().rposition(|l| l.starts_with("Error: ")) {
        let block: Vec<&str> = lines[start..]
            .iter()
            .take_while(|l| !l.trim_start().starts_with("Stack backtrace"))
            .take(n.max(1))
            .copied()
            .collect();
        return block.join("\n").trim_end().to_string();
    }
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Finds executable `bin`: in `bin_dir` if given, else next to the running executable, else on
/// PATH.
pub fn find_bin(bin: &str, bin_dir: Option<&Path>) -> Result<PathBuf, LaunchError> {
    let mut looked = Vec::new();
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = bin_dir {
        dirs.push(d.to_path_buf());
    } else {
        if let Some(d) =
            std::env::current_exe().ok().and_then(|e| e.parent().map(Path::to_path_buf))
        {
            dirs.push(d);
        }
        if let Some(path) = std::env::var_os("PATH") {
            dirs.extend(std::env::split_paths(&path));
        }
    }
    for d in dirs {
        let p = d.join(bin);
        if p.is_file() {
            return Ok(p);
        }
        looked.push(d.display().to_string());
    }
    Err(LaunchError::NoBinary { bin: bin.into(), looked: looked.join(", ") })
}

#[allow(unsafe_code)]
mod sys {
    use std::process::Command;

    /// Sends SIGTERM to `pid`.
    pub fn sigterm(pid: u32) {
        let Ok(pid) = libc::pid_t::try_from(pid) else { return };
        // SAFETY: kill(2) takes plain integers and touches no memory of ours; `pid` is a child
        // we spawned and have not reaped (a reaped pid is never signalled: callers poll first).
        unsafe {
            libc::kill(pid, libc::SIGTERM);
        }
    }

    /// Has the child receive SIGTERM when the launcher dies, and runs it at niceness at least `nice`.
    #[cfg(target_os = "linux")]
    pub fn prepare_child(c: &mut Command, nice: u8) {
        use std::os::unix::process::CommandExt;
        let nice = libc::c_int::from(nice);
        // SAFETY: the closure runs in the forked child before exec and only calls prctl(2) and
        // setpriority(2), which are async-signal-safe system calls that allocate nothing.
        unsafe {
            c.pre_exec(move || {
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) == -1 {
                    return Err(std::io::Error::last_os_error());
                }
                // Raise only: an unprivileged process cannot lower its niceness again.
                if nice > libc::getpriority(libc::PRIO_PROCESS, 0)
                    && libc::setpriority(libc::PRIO_PROCESS, 0, nice) == -1
                {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }

    /// Elsewhere, children outlive a killed launcher (it still stops them on every normal path)
    /// and run at the launcher's priority.
    #[cfg(not(target_os = "linux"))]
    pub fn prepare_child(_c: &mut Command, _nice: u8) {}
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::Role;

    fn sh(name: &str, script: &str) -> NodeCommand {
        NodeCommand {
            name: name.into(),
            bin: "sh".into(),
            args: vec!["-c".into(), script.into()],
            health: String::new(),
            role: Role::Node,
            nice: 0,
        }
    }

    fn dir() -> PathBuf {
        let d = std::env::temp_dir().join(format!("rpl-launch-sup-{}", std::process::id()));
        std::fs::create_dir_all(&d).expect("dir");
        d
    }

    #[test]
    fn exits_are_seen_and_described_with_the_log() {
        let sh_bin = find_bin("sh", None).expect("sh on PATH");
        let mut p = Proc::spawn(
            &sh("fails", "echo starting; echo oops >&2; exit 3"),
            &sh_bin,
            &dir().join("f.log"),
        )
        .expect("spawn");
        let t = Instant::now();
        while p.poll().is_none() && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert_eq!(describe(p.poll().expect("ended")), "exited with status 3");
        assert_eq!(p.log_tail(1), "oops");
        assert_eq!(p.log_tail(5), "starting\noops");
    }

    #[test]
    fn stop_all_terminates_and_kills_what_ignores_sigterm() {
        let sh_bin = find_bin("sh", None).expect("sh on PATH");
        let d = dir();
        let mut polite =
            Proc::spawn(&sh("polite", "exec sleep 30"), &sh_bin, &d.join("p.log")).expect("spawn");
        let mut stubborn = Proc::spawn(
            &sh("stubborn", "trap '' TERM; echo ready; while true; do sleep 0.05; done"),
            &sh_bin,
            &d.join("s.log"),
        )
        .expect("spawn");
        // Let the trap be installed.
        let t = Instant::now();
        while stubborn.log_tail(1) != "ready" && t.elapsed() < Duration::from_secs(10) {
            std::thread::sleep(Duration::from_millis(10));
        }
        let notes = stop_all([&mut polite, &mut stubborn], Duration::from_millis(300));
        assert_eq!(describe(polite.poll().expect("stopped")), "killed by signal 15 (SIGTERM)");
        assert_eq!(describe(stubborn.poll().expect("killed")), "killed by signal 9 (SIGKILL)");
        assert_eq!(notes, vec!["stubborn did not stop in 0.3 s: killed".to_string()]);
    }

    #[cfg(target_os = "linux")]
    #[test]
    fn a_niced_node_runs_at_its_niceness() {
        let sh_bin = find_bin("sh", None).expect("sh on PATH");
        // Field 19 of /proc/self/stat is the niceness (the command field has no spaces here).
        let script = "cut -d' ' -f19 /proc/self/stat";
        let nice_of = |nice: u8, log: &str| {
            let mut p =
                Proc::spawn(&NodeCommand { nice, ..sh("n", script) }, &sh_bin, &dir().join(log))
                    .expect("spawn");
            let t = Instant::now();
            while p.poll().is_none() && t.elapsed() < Duration::from_secs(10) {
                std::thread::sleep(Duration::from_millis(10));
            }
            p.log_tail(1).parse::<i32>().expect("a niceness")
        };
        let base = nice_of(0, "n0.log");
        assert_eq!(nice_of(12, "n12.log"), base.max(12));
    }

    #[test]
    fn the_error_of_a_main_is_picked_out_of_its_log() {
        let log = "INFO started\nError: sim.timestep: must be > 0\n\nCaused by:\n    bad\n\nStack backtrace:\n   0: main\n";
        assert_eq!(
            error_excerpt(log, 8),
            "Error: sim.timestep: must be > 0\n\nCaused by:\n    bad"
        );
        assert_eq!(error_excerpt("a\nb\nc", 2), "b\nc");
    }

    #[test]
    fn a_missing_binary_says_where_it_looked() {
        let e =
            find_bin("rpl-no-such-node", Some(Path::new("/nonexistent/bin"))).expect_err("missing");
        assert!(
            e.to_string().contains("rpl-no-such-node")
                && e.to_string().contains("/nonexistent/bin"),
            "{e}"
        );
    }
}
