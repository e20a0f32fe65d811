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
//! the host needs no window system; `start`, the page's entry point, builds the app on the
//! canvas (the app uses the glue, the glue does not know the app).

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

/// Starts the console on the page's `#console` canvas.
#[cfg(target_arch = "wasm32")]
#[wasm_bindgen::prelude::wasm_bindgen(start)]
pub fn start() -> Result<(), wasm_bindgen::JsValue> {
    use wasm_bindgen::JsCast as _;
    use wasm_bindgen::JsValue;

    let document = web_sys::window()
        .and_then(|w| w.document())
        .ok_or_else(|| JsValue::from_str("no document"))?;
    let canvas = document
        .get_element_by_id("console")
        .ok_or_else(|| JsValue::from_str("the page has no #console canvas"))?
        .dyn_into::<web_sys::HtmlCanvasElement>()?;
    let runner = eframe::WebRunner::new();
    wasm_bindgen_futures::spawn_local(async move {
        let started = runner
            .start(
                canvas,
                eframe::WebOptions::default(),
                Box::new(|cc| Ok(Box::new(app::ConsoleApp::new(&cc.egui_ctx)))),
            )
            .await;
        let text = match started {
            Ok(()) => None,
            Err(e) => Some(format!("the console failed to start: {e:?}")),
        };
        if let Some(el) = document.get_element_by_id("loading") {
            match text {
                None => el.remove(),
                Some(t) => el.set_text_content(Some(&t)),
            }
        }
    });
    Ok(())
}
