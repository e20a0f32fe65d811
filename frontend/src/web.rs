//! Browser glue (wasm32 only): the WebSocket, `fetch`, the clock and the page state element.
//! Everything here only moves data; decisions live in the host-tested modules. The app uses this
//! glue, never the other way round: the entry point that builds the app is `start` in `lib.rs`.

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use eframe::egui;
use wasm_bindgen::JsCast as _;
use wasm_bindgen::prelude::*;
use wasm_bindgen_futures::JsFuture;
use web_sys::{CloseEvent, MessageEvent, Request, RequestInit, Response, WebSocket};

/// Seconds since the page was opened (`performance.now()`), the console's one clock.
pub fn now_s() -> f64 {
    web_sys::window()
        .and_then(|w| w.performance())
        .map_or(0.0, |p| p.now() / 1000.0)
}

/// The WebSocket URL of the server that served this page (never with the token).
pub fn ws_url() -> String {
    let loc = web_sys::window().map(|w| w.location());
    let proto = loc
        .as_ref()
        .and_then(|l| l.protocol().ok())
        .unwrap_or_default();
    let host = loc
        .as_ref()
        .and_then(|l| l.host().ok())
        .unwrap_or_else(|| "127.0.0.1:8080".into());
    crate::page::ws_url(&proto, &host)
}

/// The server's token from the page's `#token=` (a server bound beyond loopback, or started with
/// `--token`, needs it for commands), kept for the REST requests' `Authorization` header. Once
/// read it leaves the address bar (and the tab's history entry) for the tab's `sessionStorage`,
/// so a reload keeps it and a screenshot or a shared URL does not carry it.
pub fn page_token() -> Option<String> {
    const KEY: &str = "pneumarm-token";
    let window = web_sys::window();
    let location = window.as_ref().map(web_sys::Window::location);
    let hash = location
        .as_ref()
        .and_then(|l| l.hash().ok())
        .unwrap_or_default();
    let storage = window
        .as_ref()
        .and_then(|w| w.session_storage().ok().flatten());
    let token = match crate::page::token_from_hash(&hash) {
        Some(token) => {
            if let Some(s) = &storage {
                // Without storage (a private window may refuse it) a reload needs the URL again.
                let _ = s.set_item(KEY, &token);
            }
            if let (Some(w), Some(l)) = (&window, &location)
                && let Ok(history) = w.history()
            {
                let url = format!(
                    "{}{}{}",
                    l.pathname().unwrap_or_default(),
                    l.search().unwrap_or_default(),
                    crate::page::hash_without_token(&hash)
                );
                // If the browser refuses, the token stays visible; nothing else changes.
                let _ = history.replace_state_with_url(&JsValue::NULL, "", Some(&url));
            }
            Some(token)
        }
        None => storage
            .and_then(|s| s.get_item(KEY).ok().flatten())
            .filter(|t| !t.is_empty()),
    };
    TOKEN.with(|t| t.borrow_mut().clone_from(&token));
    token
}

/// The name this console holds the lease under: kept in the tab's `sessionStorage` (a reload
/// keeps it, another tab gets its own), else drawn once from `Math.random`.
pub fn console_name() -> String {
    const KEY: &str = "pneumarm-console-name";
    let storage = web_sys::window().and_then(|w| w.session_storage().ok().flatten());
    if let Some(name) = storage
        .as_ref()
        .and_then(|s| s.get_item(KEY).ok().flatten())
        .filter(|n| n.starts_with("console-"))
    {
        return name;
    }
    // 16 bits from [0, 1): the product is below 65536, so the cast keeps every value.
    let name = crate::page::console_name((js_sys::Math::random() * 65536.0) as u16);
    if let Some(s) = &storage {
        // Without storage (a private window may refuse it) the name lasts as long as the page.
        let _ = s.set_item(KEY, &name);
    }
    name
}

/// Writes the page state for tests into `#console-state`.
pub fn set_page_state(json: &str) {
    if let Some(el) = web_sys::window()
        .and_then(|w| w.document())
        .and_then(|d| d.get_element_by_id("console-state"))
    {
        el.set_text_content(Some(json));
    }
}

/// Whether the page is visible (not a background tab or a minimised window): the console keeps
/// its lease alive only then.
pub fn page_visible() -> bool {
    web_sys::window()
        .and_then(|w| w.document())
        .is_none_or(|d| !d.hidden())
}

thread_local! {
    /// The console's operator lease id, sent as `X-Pneumarm-Lease` on every REST request.
    static LEASE: RefCell<Option<String>> = const { RefCell::new(None) };
    /// The server's token, sent as `Authorization: Bearer` on every REST request.
    static TOKEN: RefCell<Option<String>> = const { RefCell::new(None) };
}

/// The lease id REST requests carry from now on (`None`: none); while there is one, the socket's
/// timer keeps it alive.
pub fn set_lease(id: Option<&str>) {
    LEASE.with(|l| *l.borrow_mut() = id.map(str::to_owned));
}

/// Sets the document title (the browser tab says when the link is down).
pub fn set_title(title: &str) {
    if let Some(d) = web_sys::window().and_then(|w| w.document()) {
        d.set_title(title);
    }
}

/// What a socket reported.
pub enum SocketEvent {
    /// It opened.
    Open,
    /// A text frame arrived, at this time (s, [`now_s`]).
    Text(String, f64),
    /// It closed or failed, with a reason for the banner.
    Closed(String),
}

type Queue<T> = Rc<RefCell<VecDeque<T>>>;

/// A browser WebSocket whose callbacks queue events for the next frame, and whose timer keeps the
/// console's lease alive ([`crate::lease::keepalive`]) whether or not frames run. Dropping it
/// stops the timer, closes the socket and detaches the callbacks, so a replaced socket can never
/// report into the new one.
pub struct Socket {
    ws: WebSocket,
    events: Queue<SocketEvent>,
    keepalive: i32,
    _on_keepalive: Closure<dyn FnMut()>,
    _on_open: Closure<dyn FnMut()>,
    _on_message: Closure<dyn FnMut(MessageEvent)>,
    _on_close: Closure<dyn FnMut(CloseEvent)>,
    _on_error: Closure<dyn FnMut()>,
}

impl Socket {
    /// Opens a socket to `url`; `ctx` is asked to repaint whenever something arrives.
    pub fn connect(url: &str, ctx: &egui::Context) -> Result<Self, JsValue> {
        let ws = WebSocket::new(url)?;
        let events: Queue<SocketEvent> = Rc::default();
        let push = |events: &Queue<SocketEvent>, ctx: &egui::Context| {
            let (events, ctx) = (events.clone(), ctx.clone());
            move |e: SocketEvent| {
                events.borrow_mut().push_back(e);
                ctx.request_repaint();
            }
        };
        let on_open = {
            let push = push(&events, ctx);
            Closure::<dyn FnMut()>::new(move || push(SocketEvent::Open))
        };
        let on_message = {
            let push = push(&events, ctx);
            Closure::<dyn FnMut(MessageEvent)>::new(move |e: MessageEvent| {
                // The protocol is JSON text; a binary frame is not ours and is ignored.
                if let Some(text) = e.data().as_string() {
                    if let Some(lease) = crate::lease::granted_id(&text) {
                        set_lease(Some(&lease));
                    }
                    push(SocketEvent::Text(text, now_s()));
                }
            })
        };
        let on_close = {
            let push = push(&events, ctx);
            Closure::<dyn FnMut(CloseEvent)>::new(move |e: CloseEvent| {
                let reason = if e.reason().is_empty() {
                    format!("closed (code {})", e.code())
                } else {
                    format!("closed (code {}: {})", e.code(), e.reason())
                };
                push(SocketEvent::Closed(reason));
            })
        };
        let on_error = {
            let push = push(&events, ctx);
            Closure::<dyn FnMut()>::new(move || {
                push(SocketEvent::Closed("connection failed".into()))
            })
        };
        ws.set_onopen(Some(on_open.as_ref().unchecked_ref()));
        ws.set_onmessage(Some(on_message.as_ref().unchecked_ref()));
        ws.set_onclose(Some(on_close.as_ref().unchecked_ref()));
        ws.set_onerror(Some(on_error.as_ref().unchecked_ref()));
        let on_keepalive = {
            let ws = ws.clone();
            Closure::<dyn FnMut()>::new(move || {
                let holds = LEASE.with(|l| l.borrow().is_some());
                if let Some(msg) = crate::lease::keepalive(holds, page_visible())
                    && ws.ready_state() == WebSocket::OPEN
                    && let Ok(text) = serde_json::to_string(&msg)
                {
                    // A retain that fails to go out is the same as one not sent: the lease
                    // goes stale and the next command takes it again.
                    let _ = ws.send_with_str(&text);
                }
            })
        };
        let keepalive = web_sys::window()
            .ok_or_else(|| JsValue::from_str("no window"))?
            .set_interval_with_callback_and_timeout_and_arguments_0(
                on_keepalive.as_ref().unchecked_ref(),
                (crate::lease::RETAIN_PERIOD_S * 1000.0) as i32,
            )?;
        Ok(Self {
            ws,
            events,
            keepalive,
            _on_keepalive: on_keepalive,
            _on_open: on_open,
            _on_message: on_message,
            _on_close: on_close,
            _on_error: on_error,
        })
    }

    /// Sends a text frame; false if the socket is not open.
    pub fn send(&self, text: &str) -> bool {
        self.ws.ready_state() == WebSocket::OPEN && self.ws.send_with_str(text).is_ok()
    }

    /// Everything that happened since the last call.
    pub fn drain(&self) -> Vec<SocketEvent> {
        self.events.borrow_mut().drain(..).collect()
    }
}

impl Drop for Socket {
    fn drop(&mut self) {
        if let Some(w) = web_sys::window() {
            w.clear_interval_with_handle(self.keepalive);
        }
        self.ws.set_onopen(None);
        self.ws.set_onmessage(None);
        self.ws.set_onclose(None);
        self.ws.set_onerror(None);
        // Closing an already closed socket is harmless; nothing to report if it fails.
        let _ = self.ws.close();
    }
}

/// A finished HTTP request: status (0 if it never got an answer) and body text.
pub struct HttpDone<T> {
    /// What the caller tagged the request with.
    pub tag: T,
    /// HTTP status, 0 for a network failure.
    pub status: u16,
    /// Body text, or the failure.
    pub body: String,
}

/// Sends `method url`, with `json_body` as an `application/json` body if given; the answer is
/// pushed to `done` and `ctx` repainted.
pub fn http<T: 'static>(
    method: &str,
    url: &str,
    json_body: Option<String>,
    tag: T,
    done: &Queue<HttpDone<T>>,
    ctx: &egui::Context,
) {
    let (method, url, done, ctx) = (
        method.to_string(),
        url.to_string(),
        done.clone(),
        ctx.clone(),
    );
    wasm_bindgen_futures::spawn_local(async move {
        let answer = async {
            let window = web_sys::window().ok_or_else(|| JsValue::from_str("no window"))?;
            let init = RequestInit::new();
            init.set_method(&method);
            if let Some(b) = &json_body {
                init.set_body(&JsValue::from_str(b));
            }
            let request = Request::new_with_str_and_init(&url, &init)?;
            if json_body.is_some() {
                request.headers().set("content-type", "application/json")?;
            }
            if let Some(lease) = LEASE.with(|l| l.borrow().clone()) {
                request.headers().set("x-pneumarm-lease", &lease)?;
            }
            if let Some(token) = TOKEN.with(|t| t.borrow().clone()) {
                request
                    .headers()
                    .set("authorization", &format!("Bearer {token}"))?;
            }
            let response: Response = JsFuture::from(window.fetch_with_request(&request))
                .await?
                .dyn_into()?;
            let status = response.status();
            let body = JsFuture::from(response.text()?)
                .await?
                .as_string()
                .unwrap_or_default();
            Ok::<_, JsValue>((status, body))
        }
        .await;
        let (status, body) = answer.unwrap_or_else(|e| (0, format!("request failed: {e:?}")));
        done.borrow_mut().push_back(HttpDone { tag, status, body });
        ctx.request_repaint();
    });
}
