//! `pneumarm-console`: the operator console (DESIGN.md §6).
//!
//! Everything that decides what the operator sees lives in plain modules that build and test on
//! the host: [`view`] (arm-to-screen transform, margins, colours, bar scaling), [`history`] (plot
//! buffers), [`link`] (connection state, reconnect back-off, staleness, latency), [`throttle`]
//! (teleop and preview rate limits) and [`model`] (the console's state fed by server messages).
//! The eframe app (`app`) and its browser glue (`web`) build only for wasm32, so `cargo test` on
//! the host needs no window system.

pub mod history;
pub mod link;
pub mod model;
pub mod throttle;
pub mod view;

#[cfg(target_arch = "wasm32")]
mod app;
#[cfg(target_arch = "wasm32")]
mod draw;
#[cfg(target_arch = "wasm32")]
mod web;
