//! Every launch profile and scenario in `config/` loads, and every file a profile names exists.

use std::path::{Path, PathBuf};

use rpl_launch::profile::{Pace, Profile, Role, RunOptions, Target};

fn config() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config")
}

fn yamls(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("config dir")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "yaml"))
        .collect();
    v.sort();
    v
}

#[test]
fn every_launch_profile_loads_and_names_existing_files() {
    let profiles = yamls(&config().join("launch"));
    assert!(profiles.len() >= 4, "{profiles:?}");
    for path in profiles {
        let p = Profile::load(&path).unwrap_or_else(|e| panic!("{e}"));
        let base = path.parent().expect("dir");
        if let Some(s) = &p.scenario {
            assert!(base.join(s).is_file(), "{}: scenario {s}", path.display());
        }
        for pace in [Pace::Lockstep, Pace::Realtime] {
            let run = RunOptions {
                scenario: Some(config().join("scenarios/falcon_stand.yaml")),
                pace,
                duration: Some(1.0),
                domain_id: 0,
                network: "loopback".into(),
                extra_sets: Vec::new(),
                run_dir: "/tmp/run".into(),
                no_record: false,
                recorder_args: Vec::new(),
            };
            for c in p.commands(base, &run).expect("commands") {
                let cfg = PathBuf::from(&c.args[1]);
                assert!(
                    cfg.is_file(),
                    "{}: node {} config {}",
                    path.display(),
                    c.name,
                    cfg.display()
                );
                assert_eq!(
                    c.args.contains(&"--use-sim-time".to_string()),
                    p.target == Target::Sim && c.role != Role::Sim,
                    "{}: node {} runs on the sim's clock unless it is the sim",
                    path.display(),
                    c.name
                );
            }
        }
    }
}

#[test]
fn every_scenario_loads() {
    let files = yamls(&config().join("scenarios"));
    assert!(files.len() >= 5);
    for path in files {
        let f = rpl_scenario::load(&path, &[]).unwrap_or_else(|e| panic!("{e}"));
        assert!(f.scenario.duration() > 0.0, "{}", path.display());
    }
}
