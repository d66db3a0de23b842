//! The sim's pure core: the world, the command gate, and episodes, driven by whoever owns the
//! transport (the node, a test, a benchmark).

use rpl_msgs::unitree_hg::{LowCmd, LowState};

use crate::{
    EpisodeSample, SimError, World,
    config::SimConfig,
    gate::{CommandGate, GateCounts, Rejection},
    height_scan::{HeightScanner, ScanFrame},
};

/// Counters a sim run reports.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SimCounts {
    /// Physics steps taken (all episodes).
    pub steps: u64,
    /// Command gate counters.
    pub gate: GateCounts,
    /// Episodes started.
    pub episodes: u64,
}

/// World + command gate + episode sampling.
pub struct Sim {
    world: World,
    gate: CommandGate,
    config: SimConfig,
    lowstate: LowState,
    scanner: Option<HeightScanner>,
    episode: u64,
    total_steps: u64,
}

impl Sim {
    /// Builds the world from `config` (the model at `model_path`) and starts episode 0.
    pub fn new(config: SimConfig, model_path: &std::path::Path) -> Result<Sim, SimError> {
        let world = World::new(&config, model_path)?;
        let scanner = config.height_scan.enabled.then(|| HeightScanner::new(&config.height_scan));
        let mut sim = Sim {
            world,
            gate: CommandGate::new(0),
            config,
            lowstate: LowState::default(),
            scanner,
            episode: 0,
            total_steps: 0,
        };
        sim.start_episode(0);
        Ok(sim)
    }

    /// Starts episode `n`: initial state, freshly drawn randomization, no command in force.
    pub fn start_episode(&mut self, n: u64) {
        self.episode = n;
        let s = EpisodeSample::draw(
            &self.config.randomization,
            n,
            self.world.nbody(),
            self.config.timestep,
        );
        self.gate.reset(s.delay_steps);
        self.world.reset(s);
        self.refresh();
    }

    /// Offers a received LowCmd; it applies from the next physics step (plus any control delay)
    /// if it passes the gate.
    pub fn offer(&mut self, cmd: &LowCmd) -> Result<(), Rejection> {
        self.gate.offer(cmd, self.world.steps() + 1)
    }

    /// Takes one physics step with the command in force and refreshes the LowState.
    pub fn advance(&mut self) {
        let step = self.world.steps() + 1;
        let cmd = *self.gate.command_for(step);
        self.world.step(&cmd);
        self.total_steps += 1;
        self.refresh();
    }

    fn refresh(&mut self) {
        self.world.fill_lowstate(&mut self.lowstate, self.config.mode_machine);
        if let Some(s) = self.scanner.as_mut() {
            let step = self.world.steps();
            if step == 0 {
                s.clear();
            }
            if s.due(step) {
                let base = self.world.base_state();
                s.points(base.position, base.orientation);
                let (points, z) = s.terrain_z_mut();
                self.world.terrain_heights(points, z);
                s.fill(base.position[2], self.lowstate.tick, self.world.time());
            }
        }
    }

    /// The state after the latest step (tick = steps in this episode), CRC stamped.
    pub fn lowstate(&self) -> &LowState {
        &self.lowstate
    }

    /// The height scan of the current state, if it is a scan tick (`height_scan.enabled`,
    /// every `height_scan.every` steps from tick 0): its `tick` is [`Sim::lowstate`]'s.
    pub fn height_scan(&self) -> Option<ScanFrame<'_>> {
        self.scanner.as_ref()?.latest().filter(|f| f.tick == self.lowstate.tick)
    }

    /// The latest height scan, whatever tick it is from.
    pub fn latest_height_scan(&self) -> Option<ScanFrame<'_>> {
        self.scanner.as_ref()?.latest()
    }

    /// The world (ground truth, model).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// Counters.
    pub fn counts(&self) -> SimCounts {
        SimCounts { steps: self.total_steps, gate: self.gate.counts(), episodes: self.episode + 1 }
    }

    /// Whether a good command has arrived in this episode.
    pub fn commanded(&self) -> bool {
        self.gate.received_any()
    }
}
