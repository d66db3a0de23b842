//! `rpl-policy`: the policy node (in progress).
fn main() {}
