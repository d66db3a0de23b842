//! `rpl-sim-bench`: the sim's speed (in progress).
fn main() {}
