//! The lab's subcommands, one per file: `figure`, `step-test`, `tune` (`bench` has its folder).

pub mod figure;
pub mod step_test;
pub mod tune;
