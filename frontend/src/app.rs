//! The eframe app (wasm32 only): each frame pumps the link, draws the panels and turns the
//! operator's input into commands. Drawing helpers are in `draw`; decisions in the host modules.
//!
//! One piece: [`ConsoleApp`]'s panels and its pump share the app's state (the socket, the HTTP
//! answers, the throttles, the replay bar) within one frame; what could stand apart already does
//! (`draw`, `model`, `throttle`, `replay`).

use std::cell::RefCell;
use std::collections::VecDeque;
use std::rc::Rc;

use eframe::egui::{self, Color32, RichText};
use pneumarm::protocol::{ClientMsg, ControllerKind, Token};

use crate::command::{Command, Sent};
use crate::draw;
use crate::lease::Gate;
use crate::link::Action;
use crate::model::Console;
use crate::page::{self, PageState, ReplayPage};
use crate::replay::{self, ReplayBar};
use crate::status;
use crate::throttle::{PreviewThrottle, TeleopThrottle};
use crate::view::ArmTransform;
use crate::web::{self, HttpDone, Socket, SocketEvent};

/// What an HTTP request was for.
pub enum HttpTag {
    /// An IK preview of a hovered goal.
    Ik([f64; 2]),
    /// The REST fallback of a command that could not go over the socket.
    Rest(&'static str),
    /// The reachable workspace.
    Workspace,
    /// The payload (`GET`, or the answer to a change).
    Payload,
    /// `GET /api/replay`: whether the server replays, and where.
    ReplayStatus,
    /// `POST /api/replay` from the time bar, named for the notice.
    ReplayControl(&'static str),
}

/// The operator console.
pub struct ConsoleApp {
    console: Console,
    socket: Option<Socket>,
    http: Rc<RefCell<VecDeque<HttpDone<HttpTag>>>>,
    teleop: TeleopThrottle,
    preview: PreviewThrottle,
    frames: u64,
    first_arm_ms: Option<f64>,
    arm_view: Option<ArmTransform>,
    joints_px: Vec<[f32; 2]>,
    estop_px: Option<[f32; 2]>,
    teleop_sent: u64,
    title: &'static str,
    /// The payload being entered, g (applied with the button).
    payload_edit_g: f64,
    replay: ReplayBar,
    /// Where a drag on the time bar stands, 0..1, until it is let go.
    seek_drag: Option<f64>,
    replay_button_px: Option<[f32; 2]>,
    replay_bar_px: Option<[f32; 3]>,
    /// A REST command waiting for the lease this console asked for.
    deferred: Option<Deferred>,
    take_control_px: Option<[f32; 2]>,
    release_px: Option<[f32; 2]>,
}

/// A REST command that needs the lease, held back until it is granted.
struct Deferred {
    method: &'static str,
    url: String,
    body: Option<String>,
    tag: HttpTag,
}

impl ConsoleApp {
    /// A console that starts connecting at its first frame.
    pub fn new(ctx: &egui::Context) -> Self {
        ctx.set_theme(egui::Theme::Dark);
        let mut console = Console::new();
        console.link = crate::link::Link::with_token(web::page_token().map(Token));
        console.client = web::console_name();
        Self {
            console,
            socket: None,
            http: Rc::default(),
            teleop: TeleopThrottle::default(),
            preview: PreviewThrottle::default(),
            frames: 0,
            first_arm_ms: None,
            arm_view: None,
            joints_px: Vec::new(),
            estop_px: None,
            teleop_sent: 0,
            title: "",
            payload_edit_g: 0.0,
            replay: ReplayBar::default(),
            seek_drag: None,
            replay_button_px: None,
            replay_bar_px: None,
            deferred: None,
            take_control_px: None,
            release_px: None,
        }
    }

    /// Socket events, link timers and HTTP answers.
    ///
    /// One piece: every source the console polls once a frame (the socket, the link's timers, each
    /// kind of HTTP answer), in the order their effects must apply.
    fn pump(&mut self, ctx: &egui::Context, now_s: f64) {
        if let Some(socket) = &self.socket {
            for ev in socket.drain() {
                match ev {
                    SocketEvent::Open => {
                        self.replay.link_opened();
                        for m in self.console.link.opened(now_s) {
                            self.console.queue(m);
                        }
                    }
                    // Stamped on arrival, not at this (possibly much later) frame, so that the
                    // latency and staleness shown are the link's and not the renderer's.
                    SocketEvent::Text(t, at_s) => self.console.handle_text(&t, at_s),
                    SocketEvent::Closed(reason) => {
                        self.console.link_lost(now_s, &reason);
                        self.socket = None;
                        break;
                    }
                }
            }
        }
        match self.console.link.poll(now_s) {
            Action::Connect => match Socket::connect(&web::ws_url(), ctx) {
                Ok(s) => {
                    self.console.link.connecting(now_s);
                    self.socket = Some(s);
                }
                Err(e) => self
                    .console
                    .link_lost(now_s, &format!("cannot open a socket: {e:?}")),
            },
            Action::Close => self.socket = None,
            Action::None => {}
        }
        if let Some(ping) = self.console.link.ping(now_s) {
            self.console.queue(ping);
        }
        if self.console.workspace_request(now_s) {
            let http = &self.http;
            web::http("GET", "/api/workspace", None, HttpTag::Workspace, http, ctx);
            web::http("GET", "/api/payload", None, HttpTag::Payload, http, ctx);
        }
        if self.console.link.is_open() && self.replay.poll(now_s) {
            web::http(
                "GET",
                replay::URL,
                None,
                HttpTag::ReplayStatus,
                &self.http,
                ctx,
            );
        }
        let done: Vec<_> = self.http.borrow_mut().drain(..).collect();
        for d in done {
            match d.tag {
                HttpTag::Ik(target) => {
                    self.preview.done();
                    self.console.ik_answer(target, d.status, &d.body);
                }
                HttpTag::Workspace => self.console.workspace_answer(d.status, &d.body, now_s),
                HttpTag::Payload => {
                    let before = self.console.payload.as_ref().map(|p| p.mass_kg);
                    self.console.payload_answer(d.status, &d.body, now_s);
                    if let Some(p) = &self.console.payload
                        && before != Some(p.mass_kg)
                    {
                        self.payload_edit_g = p.mass_kg * 1e3;
                    }
                }
                HttpTag::Rest(what) => {
                    let ok = (200..300).contains(&d.status);
                    let text = if ok {
                        format!("{what}: sent over REST (the link is down)")
                    } else {
                        format!("{what} over REST failed ({}): {}", d.status, d.body)
                    };
                    self.console.note(now_s, !ok, text);
                }
                HttpTag::ReplayStatus => self.replay.answer(now_s, d.status, &d.body),
                HttpTag::ReplayControl(what) => {
                    self.replay.control_answer(now_s, d.status, &d.body);
                    if d.status != 200 {
                        let text = format!("replay {what} refused ({}): {}", d.status, d.body);
                        self.console.note(now_s, true, text);
                    }
                }
            }
        }
    }

    /// The time bar of a replay: play/pause, the position (click or drag to seek), the time.
    fn replay_bar(&mut self, ui: &mut egui::Ui, now_s: f64) {
        let ctx = ui.ctx().clone();
        let Some(status) = self.replay.status().cloned() else {
            return;
        };
        let position_s = self.replay.position_s(now_s).unwrap_or(0.0);
        ui.horizontal(|ui| {
            ui.label(
                RichText::new(" REPLAY ")
                    .strong()
                    .color(Color32::BLACK)
                    .background_color(Color32::from_rgb(110, 170, 240)),
            );
            let label = if status.playing { "Pause" } else { "Play" };
            let button = ui.add(egui::Button::new(label).min_size(egui::vec2(70.0, 26.0)));
            let c = button.rect.center();
            self.replay_button_px = Some([c.x, c.y]);
            if button.clicked()
                && let Some(req) = self.replay.toggle()
            {
                let what = if status.playing { "pause" } else { "play" };
                self.replay_post(&ctx, &req, what);
            }
            let width = (ui.available_width() - 260.0).max(120.0);
            let (rect, bar) =
                ui.allocate_exact_size(egui::vec2(width, 20.0), egui::Sense::click_and_drag());
            self.replay_bar_px = Some([rect.min.x, rect.max.x, rect.center().y]);
            let at = |p: egui::Pos2| f64::from((p.x - rect.min.x) / rect.width()).clamp(0.0, 1.0);
            if bar.dragged() {
                self.seek_drag = bar.interact_pointer_pos().map(at);
            }
            // A release may come without a pointer position: the drag's last one stands for it.
            let released = if bar.drag_stopped() {
                bar.interact_pointer_pos().map(at).or(self.seek_drag)
            } else if bar.clicked() {
                bar.interact_pointer_pos().map(at)
            } else {
                None
            };
            if let Some(f) = released
                && let Some(req) = self.replay.seek(f)
            {
                self.seek_drag = None;
                self.replay_post(&ctx, &req, "seek");
            }
            let shown = self.seek_drag.unwrap_or(if status.duration_s > 0.0 {
                position_s / status.duration_s
            } else {
                0.0
            });
            draw::time_bar(ui.painter(), rect, shown as f32);
            ui.label(replay::time_text(
                self.seek_drag.map_or(position_s, |f| f * status.duration_s),
                status.duration_s,
            ));
            ui.label(format!("× {}", status.speed));
        });
        if status.playing {
            // The bar moves between states too (a paused replay sends the same state again).
            ctx.request_repaint_after(std::time::Duration::from_millis(100));
        }
    }

    fn replay_post(
        &mut self,
        ctx: &egui::Context,
        req: &pneumarm::protocol::ReplayRequest,
        what: &'static str,
    ) {
        if let Ok(body) = serde_json::to_string(req) {
            let d = Deferred {
                method: "POST",
                url: replay::URL.into(),
                body: Some(body),
                tag: HttpTag::ReplayControl(what),
            };
            self.with_lease(ctx, d, &format!("replay {what}"));
        }
    }

    /// Sends a REST command that needs the lease: now if this console holds it, once granted if
    /// it asked for it, not at all if another client holds it (the notice says so).
    fn with_lease(&mut self, ctx: &egui::Context, d: Deferred, what: &str) {
        match self.console.lease_for(what, web::now_s()) {
            Gate::HeldBy(_) => {}
            _ if self.console.lease.holds() => self.send_rest(ctx, d),
            _ => self.deferred = Some(d),
        }
    }

    fn send_rest(&self, ctx: &egui::Context, d: Deferred) {
        web::set_lease(self.console.lease.id());
        web::http(d.method, &d.url, d.body, d.tag, &self.http, ctx);
    }

    /// The held-back REST command, once the lease is granted (dropped if it was refused).
    fn send_deferred(&mut self, ctx: &egui::Context) {
        if self.console.lease.holds() {
            if let Some(d) = self.deferred.take() {
                self.send_rest(ctx, d);
            }
        } else if !self.console.lease.pending() {
            self.deferred = None;
        }
    }

    fn send_outbox(&mut self) {
        let out = self.console.take_outbox();
        if let Some(s) = &self.socket {
            for m in out {
                if s.send(&m.to_json())
                    && let ClientMsg::Ping { id } = m
                {
                    self.console.link.ping_sent(id, web::now_s());
                }
            }
        }
    }

    fn command(&mut self, ctx: &egui::Context, cmd: Command, now_s: f64) {
        let sent = self.console.command(cmd, now_s);
        if sent == Sent::Queued && matches!(cmd, Command::Teleop(_)) {
            self.teleop_sent += 1;
        }
        // E-stop must get through if anything can: without the socket, try the REST route.
        if sent == Sent::LinkDown && cmd == Command::Estop {
            web::http(
                "POST",
                "/api/estop",
                None,
                HttpTag::Rest("e-stop"),
                &self.http,
                ctx,
            );
        }
    }

    /// The bar above the arm view: the mode, e-stop, stop and reset, the controller, the loop's
    /// figures and the status. One piece: one horizontal layout whose widgets share the console
    /// and the HTTP client, in the order they appear.
    fn top_bar(&mut self, ui: &mut egui::Ui, now_s: f64) {
        let ctx = ui.ctx().clone();
        ui.horizontal(|ui| {
            ui.heading("pneumarm");
            let (mode, controller) = self
                .console
                .state
                .as_ref()
                .map_or((None, None), |s| (Some(s.mode), Some(s.controller)));
            let mode_text = mode.map_or("—", status::mode_name);
            ui.label(
                RichText::new(format!(" {} ", mode_text.to_uppercase()))
                    .strong()
                    .color(Color32::BLACK)
                    // A mode from a stale state is last known, not current: no mode colour.
                    .background_color(if self.console.link.is_stale(now_s) {
                        Color32::GRAY
                    } else {
                        draw::mode_colour(mode)
                    }),
            );
            ui.separator();
            let estop = ui.add(
                egui::Button::new(RichText::new("E-STOP (Esc)").strong().color(Color32::WHITE))
                    .fill(Color32::from_rgb(200, 30, 30))
                    .min_size(egui::vec2(130.0, 30.0)),
            );
            let c = estop.rect.center();
            self.estop_px = Some([c.x, c.y]);
            if estop.clicked() {
                self.command(&ctx, Command::Estop, now_s);
            }
            if ui
                .add(egui::Button::new("Stop").min_size(egui::vec2(60.0, 30.0)))
                .clicked()
            {
                self.command(&ctx, Command::Stop, now_s);
            }
            // A watcher's console is read-only but for E-STOP and Stop.
            let watching = self.console.lease.watching();
            if ui
                .add_enabled(
                    !watching,
                    egui::Button::new("Reset").min_size(egui::vec2(60.0, 30.0)),
                )
                .clicked()
            {
                self.command(&ctx, Command::Reset, now_s);
            }
            ui.separator();
            ui.label("controller");
            let mut choice = controller.unwrap_or_default();
            ui.add_enabled_ui(!watching, |ui| {
                egui::ComboBox::from_id_salt("controller")
                    .selected_text(status::controller_name(choice))
                    .show_ui(ui, |ui| {
                        for k in ControllerKind::ALL {
                            ui.selectable_value(&mut choice, k, status::controller_name(k));
                        }
                    });
            });
            if controller.is_some_and(|c| c != choice) {
                self.command(&ctx, Command::Controller(choice), now_s);
            }
            ui.separator();
            self.control(ui, now_s);
            ui.separator();
            let link = &self.console.link;
            let latency = link
                .latency_s()
                .filter(|_| link.is_open())
                .map_or("—".to_string(), |l| format!("{:.1} ms", l * 1e3));
            ui.label(format!(
                "link {} · rtt {latency}",
                status::link_word(&self.console.link)
            ));
            if let Some(s) = &self.console.state {
                let l = &s.loop_stats;
                ui.label(format!(
                    "loop {:.0} Hz · p50 {:.0} µs · p99 {:.0} µs · max {:.0} µs · overruns {}",
                    l.rate_hz, l.period_p50_us, l.period_p99_us, l.period_max_us, l.overruns
                ));
            }
        });
        // One line always, so the panel's height (and with it the arm view's scale) stays put.
        let (text, colour) = match &self.console.notice {
            Some(n) if n.error => (n.text.as_str(), Color32::from_rgb(240, 170, 60)),
            Some(n) => (n.text.as_str(), Color32::LIGHT_GRAY),
            None => ("", Color32::LIGHT_GRAY),
        };
        ui.horizontal(|ui| {
            ui.set_height(18.0);
            ui.label(RichText::new(text).color(colour));
        });
    }

    /// Who has control (the operator lease), and the button to take it or give it back.
    fn control(&mut self, ui: &mut egui::Ui, now_s: f64) {
        let lease = &self.console.lease;
        let (text, colour) = if lease.holds() {
            (
                format!("control: you ({})", self.console.client),
                Color32::from_rgb(120, 200, 120),
            )
        } else {
            match lease.holder() {
                Some(h) => (
                    format!("control: {h} (watching)"),
                    Color32::from_rgb(240, 170, 60),
                ),
                None => ("control: free".to_owned(), Color32::LIGHT_GRAY),
            }
        };
        ui.label(RichText::new(text).color(colour));
        self.take_control_px = None;
        self.release_px = None;
        if self.console.lease.holds() {
            let b = ui.add(egui::Button::new("Release").min_size(egui::vec2(70.0, 30.0)));
            let c = b.rect.center();
            self.release_px = Some([c.x, c.y]);
            if b.clicked() {
                self.console.release_control(now_s);
                web::set_lease(None);
            }
        } else if !self.console.lease.pending() {
            let b = ui.add(egui::Button::new("Take control").min_size(egui::vec2(100.0, 30.0)));
            let c = b.rect.center();
            self.take_control_px = Some([c.x, c.y]);
            if b.clicked() {
                self.console.take_control(now_s);
            }
        }
    }

    /// The link banner and the faults, painted over the top of the arm view (not laid out
    /// above it, which would move the arm under the operator's pointer).
    fn overlays(&self, painter: &egui::Painter, rect: egui::Rect, now_s: f64) {
        let mut y = rect.min.y;
        let mut strip = |text: String, fill: Color32| {
            let r = egui::Rect::from_min_size(
                egui::pos2(rect.min.x, y),
                egui::vec2(rect.width(), 30.0),
            );
            painter.rect_filled(r, 0.0, fill);
            painter.text(
                r.left_center() + egui::vec2(10.0, 0.0),
                egui::Align2::LEFT_CENTER,
                text,
                egui::FontId::proportional(16.0),
                Color32::WHITE,
            );
            y += 32.0;
        };
        if let Some(text) = status::banner_text(&self.console.link, now_s) {
            strip(text, Color32::from_rgb(160, 20, 20));
        }
        if let Some(s) = &self.console.state {
            for f in &s.faults {
                strip(
                    format!("FAULT {}: {}", f.code, f.message),
                    Color32::from_rgb(120, 40, 40),
                );
            }
        }
    }

    fn arm_panel(&mut self, ui: &mut egui::Ui, now_s: f64) {
        let ctx = ui.ctx().clone();
        let size = ui.available_size();
        let (response, painter) = ui.allocate_painter(size, egui::Sense::click_and_drag());
        let drawn = draw::arm_view(&painter, response.rect, &self.console, now_s);
        self.overlays(&painter, response.rect, now_s);
        self.arm_view = drawn.transform;
        self.joints_px = drawn.joints_px;
        if drawn.arm && self.first_arm_ms.is_none() {
            self.first_arm_ms = Some(now_s * 1e3);
        }
        let Some(t) = self.arm_view else {
            return;
        };
        let to_arm = |p: egui::Pos2| t.to_arm([p.x, p.y]);
        if response.dragged() {
            if let Some(p) = response.interact_pointer_pos()
                && let Some(goal) = self.teleop.drag(now_s, to_arm(p))
            {
                self.command(&ctx, Command::Teleop(goal), now_s);
            }
            // Keep frames coming while the pointer rests, for the teleop keep-alive.
            ctx.request_repaint_after(std::time::Duration::from_millis(30));
        } else if response.drag_stopped() {
            if let Some(p) = response.interact_pointer_pos()
                && let Some(goal) = self.teleop.release(to_arm(p))
            {
                self.command(&ctx, Command::Teleop(goal), now_s);
            }
        } else if response.clicked()
            && let Some(p) = response.interact_pointer_pos()
        {
            self.command(&ctx, Command::Goal(to_arm(p)), now_s);
        }
        if let Some(p) = response.hover_pos() {
            let target = to_arm(p);
            if self.preview.hover(now_s, target) {
                web::http(
                    "GET",
                    &page::ik_url(target),
                    None,
                    HttpTag::Ik(target),
                    &self.http,
                    &ctx,
                );
            }
        }
    }

    /// The payload at the tool, and a control to change it (`PUT /api/payload`, at rest only:
    /// the server's refusal shows in the notice line).
    fn payload_row(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        let Some(p) = self.console.payload.clone() else {
            return;
        };
        ui.heading("payload at the tool");
        ui.horizontal(|ui| {
            ui.label(format!("{:.0} g now;", p.mass_kg * 1e3));
            ui.add(
                egui::DragValue::new(&mut self.payload_edit_g)
                    .range(0.0..=p.max_kg * 1e3)
                    .speed(5.0)
                    .suffix(" g"),
            );
            ui.label(format!("of {:.0} g", p.max_kg * 1e3));
            let watching = self.console.lease.watching();
            if ui
                .add_enabled(!watching, egui::Button::new("carry"))
                .clicked()
            {
                let body = format!(r#"{{"mass_kg": {}}}"#, self.payload_edit_g / 1e3);
                let d = Deferred {
                    method: "PUT",
                    url: "/api/payload".into(),
                    body: Some(body),
                    tag: HttpTag::Payload,
                };
                self.with_lease(&ctx, d, "payload");
            }
        });
        ui.separator();
    }

    fn page_state(&self, now_s: f64) -> PageState {
        let link = &self.console.link;
        PageState {
            frames: self.frames,
            mode: self
                .console
                .state
                .as_ref()
                .map(|s| status::mode_name(s.mode).to_string()),
            link: status::link_word(link).to_string(),
            stale: link.is_stale(now_s),
            arm_drawn: self.first_arm_ms.is_some() && !self.joints_px.is_empty(),
            first_arm_ms: self.first_arm_ms,
            joints_px: self.joints_px.clone(),
            origin_px: self.arm_view.map(|t| t.origin_px),
            px_per_m: self.arm_view.map(|t| t.px_per_m),
            estop_px: self.estop_px,
            latency_ms: link.latency_s().map(|l| l * 1e3),
            notice: self.console.notice.as_ref().map(|n| n.text.clone()),
            connects: link.connects(),
            banner: status::banner_text(link, now_s),
            time_s: self.console.state.as_ref().map(|s| s.time_s),
            dragging: self.teleop.active(),
            teleop_sent: self.teleop_sent,
            workspace_payload_kg: self.console.workspace.as_ref().map(|w| w.payload_kg),
            preview_closest_m: match &self.console.preview {
                Some(crate::preview::Preview::Unreachable { closest_m, .. }) => *closest_m,
                _ => None,
            },
            replay: self.replay.status().map(|s| ReplayPage {
                playing: s.playing,
                t_s: self.replay.position_s(now_s).unwrap_or(s.t_s),
                duration_s: s.duration_s,
                button_px: self.replay_button_px,
                bar_px: self.replay_bar_px,
            }),
            lease_holder: self.console.lease.holder().map(str::to_owned),
            lease_mine: self.console.lease.holds(),
            take_control_px: self.take_control_px,
            release_px: self.release_px,
        }
    }
}

impl eframe::App for ConsoleApp {
    fn clear_color(&self, _visuals: &egui::Visuals) -> [f32; 4] {
        // Opaque, and the console's one background: no view or panel needs a fill of its own, and
        // the browser needs no blend.
        draw::BACKGROUND.to_normalized_gamma_f32()
    }

    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        let now_s = web::now_s();
        self.frames += 1;
        self.pump(&ctx, now_s);

        // Esc is used by no widget here, so it can always mean e-stop (Space would press the
        // focused button instead).
        if ctx.input(|i| i.key_pressed(egui::Key::Escape)) {
            self.command(&ctx, Command::Estop, now_s);
        }

        // The panels are not filled: the frame is cleared to the console's one background colour
        // (`clear_color`), and a software renderer saves a pass over half the screen.
        let frame = egui::Frame::side_top_panel(&ctx.global_style()).fill(Color32::TRANSPARENT);
        egui::Panel::top("top")
            .frame(frame)
            .exact_size(64.0)
            .show(ui, |ui| self.top_bar(ui, now_s));
        if self.replay.status().is_some() {
            egui::Panel::top("replay")
                .frame(frame)
                .exact_size(34.0)
                .show(ui, |ui| self.replay_bar(ui, now_s));
        }
        egui::Panel::bottom("plots")
            .frame(frame)
            .resizable(false)
            .exact_size(220.0)
            .show(ui, |ui| draw::plots(ui, &self.console));
        egui::Panel::right("side")
            .frame(frame)
            .resizable(false)
            .exact_size(370.0)
            .show(ui, |ui| {
                egui::ScrollArea::vertical().show(ui, |ui| {
                    self.payload_row(ui);
                    draw::side_panel(ui, &self.console, self.console.link.is_stale(now_s));
                });
            });
        egui::CentralPanel::no_frame().show(ui, |ui| self.arm_panel(ui, now_s));

        web::set_lease(self.console.lease.id());
        self.send_deferred(&ctx);
        self.send_outbox();
        if let Ok(json) = serde_json::to_string(&self.page_state(now_s)) {
            web::set_page_state(&json);
        }
        let title = status::page_title(&self.console.link, now_s);
        if title != self.title {
            web::set_title(title);
            self.title = title;
        }
        // Timers (back-off, pings, staleness) need frames even when nothing arrives.
        ctx.request_repaint_after(std::time::Duration::from_millis(200));
    }
}
