//! The truth plant: effects the simulated arm has and the controllers' nominal model does not
//! (docs/control.md, "Truth plant"). `[sim.truth]` picks, per effect, today's structure (the
//! nominal model's own force fit, play-operator hysteresis, dead time + lag) or a structurally
//! different one, and fixes every parameter of the latter with its source or assumption in
//! `assets/arm.toml`. Only the simulator builds these; nothing here is seen by a controller.
//!
//! - [`tondu::TonduMuscle`]: Tondu-Lopez force F = S·P·((1 − εκ)² − β), fitted to DMSP-10 data
//!   points (`scripts/fit_truth_muscle.py`), not to the nominal fit.
//! - [`maxwell::MaxwellSlip`]: braid friction as a Maxwell-slip force hysteresis on the muscle's
//!   length, its slip forces growing with pressure (the controller inverts a pressure play
//!   operator, not this).
//! - [`flow::FlowValve`]: ISO 6358 mass flow through a proportional pressure regulator into a
//!   muscle whose volume changes with contraction, plus tube dead volume and supply droop.
//! - [`friction::Stribeck`]: joint bearing friction with stiction.

pub mod flow;
pub mod friction;
pub mod maxwell;
pub mod tondu;

#[cfg(test)]
mod tests;
