//! `pneumarm-console`: the operator console (docs/design.md §6).
//!
//! Everything that decides what the operator sees lives in plain modules that build and test on
//! the host: [`view`] (arm-to-screen transform, margins, colours, bar scaling), [`history`] (plot
//! buffers), [`link`] (connection state, reconnect back-off, staleness, latency), [`throttle`]
//! (teleop and preview rate limits), [`model`] (the console's state fed by server messages) with
//! [`command`] (what the operator asks for), [`lease`] (the operator lease from the console's
//! side), [`preview`] (IK previews) and [`region`] (the
//! shading of the reachable workspace), [`replay`] (the time bar of a replayed recording),
//! [`status`] (the words shown for mode, link and banner) and [`page`] (URLs, and the page state
//! exposed for tests).
//! The eframe app (`app`) and its browser glue (`web`) build only for wasm32, so `cargo test` on
//! the host needs no window system.

pub mod command;
pub mod history;
pub mod lease;
pub mod link;
pub mod model;
pub mod page;
pub mod preview;
pub mod region;
pub mod replay;
pub mod status;
pub mod throttle;
pub mod view;

#[cfg(target_arch = "wasm32")]
mod app;
#[cfg(target_arch = "wasm32")]
mod draw;
#[cfg(target_arch = "wasm32")]
mod web;
