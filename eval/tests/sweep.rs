//! Sweeps end to end in-process: FALCON (blind) walks the flat level of slope_up to its goal
//! and does not climb the steepest; the same episodes twice give identical rows; a results
//! file cut mid-line by a kill keeps its whole rows and the rerun redoes only the rest; a bad
//! sweep names its key; each way an episode ends is reported so (a fall on stairs as a fall, at
//! its time, by the check that saw it; the tilt damping; the time running out).

use std::path::{Path, PathBuf};

use rpl_eval::{Direction, Episode, FallCause, Outcome, Results, Sweep, report, run_episode};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rpl-eval-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn sweep_file(dir: &Path, body: &str) -> PathBuf {
    let p = dir.join("sweep.yaml");
    std::fs::write(&p, format!("sweep:\n{body}")).expect("sweep");
    p
}

const SMALL: &str = "  name: test
  profiles: [falcon_sim]
  families: [slope_up]
  levels: [0.0, 1.0]
  seeds: 1
  goal: 1.0
  time_limit: 4.0
";

fn profile() -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../config/launch/falcon_sim.yaml")
        .display()
        .to_string()
}

#[test]
fn the_same_episodes_give_the_same_rows_and_the_verdicts_follow_the_terrain() {
    let dir = tmp("twice");
    let mut sweep = Sweep::load(&sweep_file(&dir, SMALL), &[]).expect("sweep");
    sweep.profiles = vec![profile()];
    let eps = sweep.episodes();
    assert_eq!(eps.len(), 2);
    let run = || -> Vec<_> {
        eps.iter().map(|e| run_episode(e, &dir, "test").expect("episode")).collect()
    };
    let (a, b) = (run(), run());
    assert_eq!(a, b, "same inputs, same rows");
    // Level 0 is flat: the goal, 1 m ahead, is reached; a 37 deg slope is not climbed.
    let (flat, steep) = (&a[0], &a[1]);
    assert!(flat.success && flat.verdict == "PASS", "{flat:?}");
    assert!(flat.progress >= 1.0 && flat.fall.is_none(), "{flat:?}");
    assert_eq!(flat.outcome, Outcome::Success);
    assert!(!steep.success && steep.verdict != "PASS", "{steep:?}");
    // The report counts them per level.
    let md = report("test", &a);
    assert!(md.contains("| slope_up | 100 % [21, 100] (1/1) | 0 % [0, 79] (0/1) |"), "{md}");
    // Each row names the model it ran and the model's hash (the weights are not in git).
    let m = &flat.models["policy"];
    assert!(m.path.ends_with("policies/falcon_g1_29dof/policy.onnx"), "{m:?}");
    assert_eq!(m.sha256, rpl_eval::sha256_file(&m.path).expect("hash"));
    assert_eq!(m.sha256.len(), 64);
    // Each row names the scenario file it ran, which the episode's id names.
    assert_eq!(flat.scenario, Path::new("scenarios").join(format!("{}.yaml", flat.id)));
    assert!(dir.join(&flat.scenario).is_file());
}

#[test]
fn a_results_file_cut_mid_line_keeps_its_whole_rows_and_a_rerun_redoes_the_rest() {
    let dir = tmp("resume");
    let ep = |seed| Episode {
        profile: "falcon_sim".into(),
        family: "flat".into(),
        level: 0.0,
        seed,
        direction: Direction::Forward,
        goal: 1.0,
        speed: 0.5,
        time_limit: 4.0,
        randomization: false,
        payload: 0.0,
        policy: None,
    };
    let row = |seed| rpl_eval::Row {
        id: ep(seed).id(),
        episode: ep(seed),
        scenario: dir.join("x.yaml"),
        revision: "test".into(),
        models: Default::default(),
        success: true,
        outcome: Outcome::Success,
        verdict: "PASS".into(),
        reason: String::new(),
        fall: None,
        failure: None,
        progress: 1.0,
        dist: 1.0,
        tracking: None,
        torque: None,
        edge_contacts: 0,
        edge_time: 0.0,
        bridge: None,
        sim_time: 5.0,
    };
    let path = dir.join("results.jsonl");
    {
        let mut r = Results::open(&path).expect("open");
        r.push(row(0)).expect("push");
        r.push(row(1)).expect("push");
    }
    // A kill while writing the third row.
    let mut text = std::fs::read_to_string(&path).expect("read");
    let third = serde_json::to_string(&row(2)).expect("json");
    text.push_str(&third[..third.len() / 2]);
    std::fs::write(&path, &text).expect("write");
    let mut r = Results::open(&path).expect("reopen");
    assert!(r.is_done(&ep(0).id()) && r.is_done(&ep(1).id()) && !r.is_done(&ep(2).id()));
    assert_eq!(r.rows().len(), 2);
    r.push(row(2)).expect("push");
    drop(r);
    let r = Results::open(&path).expect("reopen");
    assert_eq!(r.rows(), &[row(0), row(1), row(2)], "the cut line is gone, the new one whole");
    // Different seeds are different episodes.
    assert_ne!(ep(0).id(), ep(1).id());
}

#[test]
fn a_bad_sweep_names_the_key() {
    let dir = tmp("bad");
    let bad = SMALL.replace("[slope_up]", "[slope_sideways]");
    let e = Sweep::load(&sweep_file(&dir, &bad), &[]).expect_err("unknown family").to_string();
    assert!(e.contains("sweep.families") && e.contains("slope_sideways"), "{e}");
    let e = Sweep::load(&sweep_file(&dir, SMALL), &["sweep.seeds=0".into()])
        .expect_err("no seeds")
        .to_string();
    assert!(e.contains("sweep.seeds"), "{e}");
    let e = Sweep::load(&sweep_file(&dir, &format!("{SMALL}  payload: 3.0\n")), &[])
        .expect_err("unknown key")
        .to_string();
    assert!(e.contains("payload"), "{e}");
}

#[test]
fn the_binary_on_two_workers_gives_the_in_process_rows_and_a_rerun_only_does_what_is_missing() {
    let dir = tmp("bin");
    let small = SMALL.replace("[falcon_sim]", &format!("[{}]", profile()));
    let sweep = sweep_file(&dir, &small);
    let out = dir.join("out");
    let run = |workers: &str| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rpl-eval"))
            .args(["--sweep", &sweep.display().to_string(), "--out", &out.display().to_string()])
            .args(["--workers", workers])
            .output()
            .expect("rpl-eval");
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    run("2");
    let path = out.join("results.jsonl");
    let full = std::fs::read_to_string(&path).expect("results");
    let mut lines: Vec<&str> = full.lines().collect();
    lines.sort();
    assert_eq!(lines.len(), 2);
    // The rows of the worker processes are the rows of this process.
    let mut here: Vec<String> = Sweep::load(&sweep, &[])
        .expect("sweep")
        .episodes()
        .iter()
        .map(|e| {
            let mut r = run_episode(e, &out, "x").expect("episode");
            r.revision = serde_json::from_str::<rpl_eval::Row>(lines[0]).expect("row").revision;
            serde_json::to_string(&r).expect("json")
        })
        .collect();
    here.sort();
    assert_eq!(lines, here);
    // A sweep killed after its first episode: the rerun runs only the second.
    let first = full.lines().next().expect("a row");
    std::fs::write(&path, format!("{first}\n")).expect("cut");
    let log = run("2");
    assert!(log.contains("2 episodes, 1 done, 1 to run"), "{log}");
    let mut again: Vec<String> =
        std::fs::read_to_string(&path).expect("results").lines().map(str::to_string).collect();
    again.sort();
    assert_eq!(again, here);
    // The report's numbers as JSON, and a comparison read back from the results.
    let sum: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("json");
    assert_eq!(sum["episodes"], 2);
    assert_eq!(sum["tables"][0]["families"]["slope_up"][0]["n"], 1);
    // And its plot, where there is a font to label it with.
    if rpl_eval::plot::find_font().is_some() {
        assert!(out.join("plots/success_forward.png").is_file());
    }
    let cmp = dir.join("cmp");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rpl-eval"))
        .args(["compare", &out.display().to_string(), "--out", &cmp.display().to_string()])
        .output()
        .expect("rpl-eval compare");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let md = std::fs::read_to_string(cmp.join("compare.md")).expect("compare.md");
    assert!(md.contains(&format!("| family | level | {} |", profile())), "{md}");
    assert_eq!(String::from_utf8_lossy(&o.stdout), md);
    // The same results twice would count every episode twice: refused.
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_rpl-eval"))
        .args(["compare", &out.display().to_string(), &path.display().to_string()])
        .output()
        .expect("rpl-eval compare");
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("is in both"));
}

#[test]
fn each_way_an_episode_ends_is_reported_as_such() {
    let dir = tmp("rules");
    let ep = |profile: &str, family: &str, level, speed, time_limit| Episode {
        profile: Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../config/launch/{profile}.yaml"))
            .display()
            .to_string(),
        family: family.into(),
        level,
        seed: 0,
        direction: Direction::Forward,
        goal: 3.0,
        speed,
        time_limit,
        randomization: false,
        payload: 0.0,
        policy: None,
    };
    let run = |e: Episode| run_episode(&e, &dir, "test").expect("episode");
    // FALCON (blind) on stairs of 0.16 m risers: it walks into the first riser and falls; the
    // course check (5 Hz) sees the pelvis under 0.45 m over the stairs.
    let stairs = run(ep("falcon_sim", "stairs_up", 0.5, 0.5, 12.0));
    assert_eq!(stairs.outcome, Outcome::Fall, "{stairs:?}");
    let fall = stairs.fall.expect("a fall");
    assert_eq!(fall.cause, FallCause::Height, "{stairs:?}");
    // It fell where the stairs begin (0.75 m from the start), after the 1 s stance and some
    // walking at 0.5 m/s, and the run stopped at that check.
    assert!(fall.t > 2.0 && fall.t < 6.0 && stairs.progress > 0.75, "{stairs:?}");
    assert!((stairs.sim_time - fall.t).abs() < 0.25, "{stairs:?}");
    assert!(stairs.reason.contains(&format!("fell at {:.2} s", fall.t)), "{stairs:?}");
    // FALCON's decoupled policy tips over on 0.05 m risers: the bridge's tilt limit damps first.
    let tilt = run(ep("falcon_dec_loco_sim", "stairs_up", 0.0, 0.5, 12.0));
    assert_eq!(tilt.outcome, Outcome::Fall, "{tilt:?}");
    assert_eq!(tilt.fall.map(|f| f.cause), Some(FallCause::Tilt), "{tilt:?}");
    assert!(tilt.failure.as_deref().is_some_and(|f| f.contains("pelvis tilt")), "{tilt:?}");
    // Too slow for the goal: standing, short of it, when the time runs out.
    let slow = run(ep("falcon_sim", "flat", 0.0, 0.2, 3.0));
    assert_eq!((slow.outcome, slow.fall), (Outcome::Timeout, None), "{slow:?}");
    // Torques: a slow walk on flat ground stays within the limits; the stairs' fall does not.
    let calm = slow.torque.as_ref().expect("torques");
    assert!(calm.peak_ratio > 0.05 && calm.peak_ratio < 1.0, "{calm:?}");
    let hard = stairs.torque.as_ref().expect("torques");
    assert!(hard.peak_ratio > calm.peak_ratio, "{hard:?} vs {calm:?}");
    let t = slow.tracking.expect("it walked for 3 s");
    assert!((t.speed_mean - 0.2).abs() < 0.1 && t.speed_rmse < 0.2, "{t:?}");
    // Foot-edge contacts: on 0.05 m risers the feet land on the treads' noses before the tilt
    // (FALCON's toe meets the 0.16 m riser's face, not its nose); flat ground has none.
    assert!(tilt.edge_contacts > 0 && tilt.edge_time > 0.0, "{tilt:?}");
    assert_eq!((slow.edge_contacts, slow.edge_time), (0, 0.0), "{slow:?}");
    // The bridge's counters: nothing rejected, no lockstep wait ran out in a healthy run.
    let b = slow.bridge.expect("the bridge's heartbeat");
    assert!(!b.any(), "{b:?}");
}

#[test]
fn randomized_episodes_differ_by_seed_and_replay_by_seed() {
    let dir = tmp("dr");
    let ep = |seed, randomization, payload| Episode {
        profile: profile(),
        family: "slope_up".into(),
        level: 0.25,
        seed,
        direction: Direction::Forward,
        goal: 1.0,
        speed: 0.5,
        time_limit: 4.0,
        randomization,
        payload,
        policy: None,
    };
    // Off, the new fields are not in the episode's JSON: the ids of earlier sweeps hold.
    let plain = serde_json::to_string(&ep(0, false, 0.0)).expect("json");
    assert!(!plain.contains("randomization") && !plain.contains("payload"), "{plain}");
    assert_eq!(ep(0, false, 0.0).sim_sets(None).expect("sets").len(), 1, "the terrain only");
    let sets = ep(3, true, 2.0).sim_sets(None).expect("sets");
    // The sim reads back the paper's ranges with the seed, and the payload's weight per hand.
    let value = sets[1].strip_prefix("sim.randomization=").expect("the randomization");
    let read: rpl_sim::config::RandomizationConfig = serde_yaml_ng::from_str(value).expect("yaml");
    let f = 2.0 * 9.80665 / 2.0;
    let paper = rpl_sim::config::RandomizationConfig::paper(3);
    assert_eq!(read, rpl_sim::config::RandomizationConfig { hand_force_z: Some([f, f]), ..paper });
    let payload_only = ep(3, false, 2.0).sim_sets(None).expect("sets");
    let read: rpl_sim::config::RandomizationConfig = serde_yaml_ng::from_str(
        payload_only[1].strip_prefix("sim.randomization=").expect("the randomization"),
    )
    .expect("yaml");
    assert!(read.enabled && read.friction.is_none() && read.hand_force_z == Some([f, f]));
    let run = |e: Episode| run_episode(&e, &dir, "test").expect("episode");
    // The pyramid slope has no random parameters: without randomization seeds are copies.
    let (a, b) = (run(ep(0, false, 0.0)), run(ep(1, false, 0.0)));
    assert_eq!((a.dist, a.tracking), (b.dist, b.tracking), "no randomization: the same walk");
    // With it, each seed is another robot (friction, masses, COM, delay), and the same seed
    // replays bit for bit.
    let (c, d) = (run(ep(0, true, 0.0)), run(ep(1, true, 0.0)));
    assert_ne!((c.dist, c.tracking), (d.dist, d.tracking), "two seeds, two robots");
    assert_eq!(run(ep(1, true, 0.0)), d, "the same seed, the same row");
    // A 2 kg payload on the hands changes the walk too.
    let e = run(ep(0, false, 2.0));
    assert_ne!((e.dist, e.tracking), (a.dist, a.tracking), "the payload acts");
}

#[test]
fn the_course_runs_both_ways_from_its_own_starts() {
    let dir = tmp("course");
    let body = format!(
        "  name: course\n  profiles: [{}]\n  families: [rpl_course]\n  levels: [0.0]\n  seeds: 1\n  \
         directions: [forward, backward]\n",
        profile()
    );
    let sweep = Sweep::load(&sweep_file(&dir, &body), &[]).expect("sweep");
    let rows: Vec<_> =
        sweep.episodes().iter().map(|e| run_episode(e, &dir, "test").expect("episode")).collect();
    let way = |d| rows.iter().find(|r| r.episode.direction == d).expect("a row each way");
    // FALCON is blind: forward it walks from the released spawn into the stairs (first riser
    // at x 1.125) and falls there, after the second of stance.
    let fwd = way(Direction::Forward);
    assert_eq!(fwd.outcome, Outcome::Fall, "{fwd:?}");
    assert!(fwd.fall.is_some_and(|f| f.t > 2.0), "{fwd:?}");
    assert!(fwd.progress > 1.0 && fwd.progress < 2.5, "{fwd:?}");
    // Backward it stands on the far-left platform (x 6.2, top 0.75 m) through the stance, then
    // walks backward off its edge toward the stones (the platform ends at x 5.35).
    let back = way(Direction::Backward);
    assert_eq!(back.outcome, Outcome::Fall, "{back:?}");
    assert!(back.fall.is_some_and(|f| f.t > 2.0), "{back:?}");
    assert!(back.progress > 0.5 && back.progress < 3.0, "{back:?}");
    // Walking backward off the platform its heel catches the platform's border.
    assert!(back.edge_contacts > 0 && back.edge_time > 0.0, "{back:?}");
    let md = report("course", &rows);
    assert!(md.contains("| 0/1 (0 % [0, 79]) | 0/1 (0 % [0, 79]) |"), "{md}");
}

#[test]
fn holosomas_blind_policies_walk_flat_ground_both_ways() {
    let models = rpl_runtime::paths::holosoma_dir();
    if !models.join("ppo_g1_29dof.onnx").is_file()
        || !models.join("fastsac_g1_29dof.onnx").is_file()
    {
        eprintln!("skipped: no holosoma models in {} (rpl_setup_holosoma)", models.display());
        return;
    }
    let dir = tmp("holosoma");
    for profile in ["holosoma_sim", "holosoma_ppo_sim"] {
        for direction in [Direction::Forward, Direction::Backward] {
            let ep = Episode {
                profile: Path::new(env!("CARGO_MANIFEST_DIR"))
                    .join(format!("../config/launch/{profile}.yaml"))
                    .display()
                    .to_string(),
                family: "flat".into(),
                level: 0.0,
                seed: 0,
                direction,
                goal: 2.0,
                speed: 0.5,
                time_limit: 8.0,
                randomization: false,
                payload: 0.0,
                policy: None,
            };
            let row = run_episode(&ep, &dir, "test").expect("episode");
            assert_eq!(row.outcome, Outcome::Success, "{profile} {direction:?}: {row:?}");
            let t = row.tracking.expect("it walked");
            assert!((t.speed_mean - 0.5).abs() < 0.2, "{profile} {direction:?}: {t:?}");
        }
    }
}

#[test]
fn a_policy_config_swapped_into_a_profile_is_what_runs_and_its_own_line_in_the_report() {
    let models = rpl_runtime::paths::holosoma_dir();
    if !models.join("ppo_g1_29dof.onnx").is_file() {
        eprintln!("skipped: no holosoma models in {} (rpl_setup_holosoma)", models.display());
        return;
    }
    let dir = tmp("swap");
    let body = format!(
        "  name: swap\n  profiles: [{}]\n  families: [flat]\n  levels: [0.0]\n  seeds: 1\n  \
         goal: 1.0\n  time_limit: 5.0\n  policies: [holosoma_ppo_g1_29dof]\n",
        profile()
    );
    let sweep = Sweep::load(&sweep_file(&dir, &body), &[]).expect("sweep");
    let eps = sweep.episodes();
    assert_eq!(eps.len(), 1);
    let row = run_episode(&eps[0], &dir, "test").expect("episode");
    // FALCON's graph ran holosoma's PPO model, and says so.
    let m = &row.models["policy"];
    assert!(m.path.ends_with("ppo_g1_29dof.onnx"), "{m:?}");
    assert_eq!(row.outcome, Outcome::Success, "{row:?}");
    let md = report("swap", std::slice::from_ref(&row));
    assert!(md.contains("+holosoma_ppo_g1_29dof, forward"), "{md}");
    // A policy that is neither a file nor a name is refused, naming it.
    let mut bad = eps[0].clone();
    bad.policy = Some("no_such_policy".into());
    let e = run_episode(&bad, &dir, "test").expect_err("no such policy").to_string();
    assert!(e.contains("no_such_policy"), "{e}");
}
