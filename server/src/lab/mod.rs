//! The lab: tooling that measures, tunes and draws the arm, apart from the serving path. The
//! experiments (step suites, runs, the tuner), the paper's figures, the benches, and the command
//! lines of `bench`, `figure`, `step-test` and `tune`. It uses the product (`cli`, `runtime`,
//! `plant`); nothing in the product uses it.

pub mod bench;
pub mod cli;
pub mod experiments;
pub mod figures;
