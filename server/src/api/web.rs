//! The console's static files at `/` (from `--web-dir`, default `web-dist/`). Without a built
//! console, `/` answers a short page that says how to build it.

use std::path::Path;

use axum::Router;
use axum::http::{StatusCode, Uri};
use axum::response::{Html, IntoResponse, Response};
use tower_http::services::ServeDir;

use super::AppState;
use super::error::ApiError;

/// The page served when no console is built.
pub const MISSING_CONSOLE_HTML: &str = r#"<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>pneumarm</title></head>
<body style="font-family: sans-serif; max-width: 40em; margin: 3em auto">
<h1>pneumarm is running</h1>
<p>The operator console is not built. Build it with <code>bash scripts/run.sh</code> (or the
console build step it runs), or point the server at a built console with
<code>pneumarm serve --web-dir DIR</code>.</p>
<p>The API works without it: <a href="/api/health">/api/health</a>,
<a href="/api/state">/api/state</a>, <a href="/api/openapi.json">/api/openapi.json</a>,
WebSocket <code>/ws</code>.</p>
</body></html>
"#;

/// Adds the console (or the how-to page) as the fallback of `router`.
pub fn with_console(router: Router<AppState>, dir: Option<&Path>) -> Router<AppState> {
    match dir {
        Some(d) if d.join("index.html").is_file() => router.fallback_service(ServeDir::new(d)),
        _ => router.fallback(missing_console),
    }
}

async fn missing_console(uri: Uri) -> Response {
    if uri.path() == "/" || uri.path() == "/index.html" {
        (StatusCode::OK, Html(MISSING_CONSOLE_HTML)).into_response()
    } else {
        ApiError::not_found(uri.path()).into_response()
    }
}
