//! The console's state, fed by server messages and operator commands, with no UI or browser in
//! sight: the app draws from it, the web glue carries its outbox, and tests drive it directly.
//!
//! One piece: [`Console`] is one state machine (a server message, a command or an answer in, the
//! state and the outbox changed); its fields are shared by every transition (the lease's grant
//! note, the pending ids, the workspace fetch), so the transitions read together here. Its tests,
//! in `model/tests.rs`, drive it through those same calls the way the web glue does.

use std::collections::VecDeque;

use pneumarm::kinematics::Chain;
use pneumarm::protocol::{
    ClientMsg, ErrorBody, ErrorCode, EventKind, LeaseReason, PROTOCOL_VERSION, PayloadAnswer,
    ServerMsg, State, WorkspaceAnswer,
};
use pneumarm::workspace::Region;

use crate::command::{Command, Sent};
use crate::history::History;
use crate::lease::{Gate, KEEPALIVE_ID, LeaseView};
use crate::link::Link;
use crate::preview::Preview;
use crate::status::{controller_name, mode_name};
use crate::view;

/// How many event lines the console keeps.
const EVENT_LINES: usize = 12;
/// How many commands with an id are remembered to name a refusal.
const PENDING_IDS: usize = 32;
/// Least time between two requests for the workspace, s (a server whose answer never matches the
/// state's payload is not asked in a loop).
const WORKSPACE_RETRY_S: f64 = 1.0;

/// The arm in use, from the server's `hello`.
#[derive(Debug, Clone)]
pub struct ArmInfo {
    /// The chain, for drawing to scale.
    pub chain: Chain,
    /// Server version.
    pub version: String,
    /// Whether commands need a token on this connection.
    pub token_required: bool,
}

/// A line for the operator: a refusal, an error, or a plain note.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    /// What to say.
    pub text: String,
    /// True for refusals and errors (drawn in the warning colour).
    pub error: bool,
    /// When, s (console clock).
    pub at_s: f64,
}

/// The console's whole state.
#[derive(Debug, Default)]
pub struct Console {
    /// The WebSocket link.
    pub link: Link,
    /// The arm, once the server said hello.
    pub arm: Option<ArmInfo>,
    /// The latest state.
    pub state: Option<State>,
    /// Plot history.
    pub history: History,
    /// Recent events, newest last.
    pub events: VecDeque<String>,
    /// The latest notice.
    pub notice: Option<Notice>,
    /// The latest IK preview.
    pub preview: Option<Preview>,
    /// The reachable workspace, once fetched (`GET /api/workspace`).
    pub workspace: Option<Workspace>,
    /// The payload and its bound, once fetched (`GET /api/payload`).
    pub payload: Option<PayloadAnswer>,
    /// Messages that could not be decoded (a newer or broken server).
    pub bad_messages: u64,
    /// The operator lease, from this console's side.
    pub lease: LeaseView,
    /// The name this console holds the lease under.
    pub client: String,
    /// What the grant of a lease this console asked for said, for the notice of the command
    /// answered next (the grant's own notice would be overwritten at once).
    granted_note: Option<String>,
    outbox: Vec<ClientMsg>,
    next_id: u64,
    pending: VecDeque<(u64, String)>,
    /// The server said the workspace changed (or a new connection began) since the last fetch.
    workspace_due: bool,
    /// A workspace request is out.
    workspace_in_flight: bool,
    /// When the last workspace request went out, s.
    workspace_asked_s: Option<f64>,
}

/// The reachable workspace the console shades, for one payload.
#[derive(Debug, Clone, PartialEq)]
pub struct Workspace {
    /// The payload it is for, kg.
    pub payload_kg: f64,
    /// The region.
    pub region: Region,
}

impl Console {
    /// A console with nothing known yet.
    pub fn new() -> Self {
        Self {
            next_id: 1,
            client: "console".into(),
            ..Self::default()
        }
    }

    /// Handles one text frame from the socket.
    pub fn handle_text(&mut self, text: &str, now_s: f64) {
        match ServerMsg::from_json(text) {
            Ok(msg) => self.handle(msg, now_s),
            Err(e) => {
                self.link.message(now_s);
                self.bad_messages += 1;
                self.note(now_s, true, format!("could not read a server message: {e}"));
            }
        }
    }

    /// Handles one decoded server message.
    ///
    /// One piece: one short arm per server message; the match is the protocol's list of what the
    /// console reacts to, read in one place.
    pub fn handle(&mut self, msg: ServerMsg, now_s: f64) {
        match msg {
            ServerMsg::Hello {
                protocol,
                version,
                pitch_m,
                base_rad,
                token_required,
                ..
            } => {
                self.link.message(now_s);
                if protocol != PROTOCOL_VERSION {
                    self.note(
                        now_s,
                        true,
                        format!(
                            "server speaks protocol {protocol}, this console {PROTOCOL_VERSION}: reload the page"
                        ),
                    );
                }
                // A new connection: the server (or its payload) may have changed meanwhile.
                self.workspace_due = true;
                match Chain::new(&pitch_m, base_rad) {
                    Ok(chain) => {
                        self.arm = Some(ArmInfo {
                            chain,
                            version,
                            token_required,
                        });
                    }
                    Err(e) => self.note(
                        now_s,
                        true,
                        format!("server sent an arm I cannot draw: {e}"),
                    ),
                }
            }
            ServerMsg::State(state) => {
                self.link.state(now_s);
                self.lease.holder_seen(state.lease_holder.clone());
                self.history.push(&state);
                self.state = Some(state);
            }
            ServerMsg::Event { kind, .. } => {
                self.link.message(now_s);
                let line = match kind {
                    EventKind::ModeChanged { from, to } => {
                        format!("mode {} → {}", mode_name(from), mode_name(to))
                    }
                    EventKind::Fault(f) => format!("fault {}: {}", f.code, f.message),
                    EventKind::ControllerChanged { controller } => {
                        format!("controller → {}", controller_name(controller))
                    }
                    EventKind::GoalReached { goal_m } => {
                        format!(
                            "goal reached ({:.0}, {:.0}) mm",
                            goal_m[0] * 1e3,
                            goal_m[1] * 1e3
                        )
                    }
                    EventKind::Workspace { payload_kg } => {
                        self.workspace_due = true;
                        format!(
                            "payload {:.0} g: the reachable region changed",
                            payload_kg * 1e3
                        )
                    }
                    EventKind::RecordingStarted { path } => format!("recording {path}"),
                    EventKind::RecordingStopped { path, error: None } => {
                        format!("recording stopped: {path}")
                    }
                    EventKind::RecordingStopped {
                        path,
                        error: Some(e),
                    } => format!("recording failed ({path}): {e}"),
                    EventKind::Lease {
                        holder,
                        previous,
                        reason,
                    } => {
                        let line = lease_line(holder.as_deref(), previous.as_deref(), reason);
                        if let Some(said) = self.lease.changed(holder, previous.as_deref(), reason)
                        {
                            self.note(now_s, true, said);
                        }
                        line
                    }
                };
                if self.events.len() == EVENT_LINES {
                    self.events.pop_front();
                }
                self.events.push_back(line);
            }
            ServerMsg::Pong { id } => self.link.pong(id, now_s),
            ServerMsg::Ack {
                id,
                goal_m,
                clamped,
                ..
            } => {
                self.link.message(now_s);
                if let Some(what) = id.and_then(|id| self.take_pending(id)) {
                    let text = match (clamped, goal_m) {
                        (Some(true), Some([x, y])) => format!(
                            "{what}: out of reach, going to the closest reachable point ({:.0}, {:.0}) mm",
                            x * 1e3,
                            y * 1e3
                        ),
                        _ => format!("{what}: accepted"),
                    };
                    let text = match self.granted_note.take() {
                        Some(g) => format!("{g}; {text}"),
                        None => text,
                    };
                    self.note(now_s, false, text);
                }
            }
            ServerMsg::LeaseGranted {
                id,
                lease_id,
                holder,
                ..
            } => {
                self.link.message(now_s);
                self.lease.granted(lease_id, holder);
                let what = id
                    .and_then(|id| self.take_pending(id))
                    .unwrap_or_else(|| "lease".into());
                let text = format!("{what}: you have control");
                self.granted_note = Some(text.clone());
                self.note(now_s, false, text);
            }
            ServerMsg::Error {
                code,
                message,
                id,
                closest_m,
            } => {
                self.link.message(now_s);
                if id == Some(KEEPALIVE_ID) {
                    // A keep-alive crossed the `lease` event that ended this console's lease;
                    // that event, before or after this refusal, tells the operator why.
                    if matches!(code, ErrorCode::LeaseRequired) {
                        self.lease.keepalive_refused();
                    }
                    return;
                }
                if matches!(code, ErrorCode::LeaseHeld | ErrorCode::LeaseRequired) {
                    self.lease.refused();
                }
                let what = id
                    .and_then(|id| self.take_pending(id))
                    .unwrap_or_else(|| "command".into());
                let text = refusal_text(&what, code, &message, closest_m);
                self.note(now_s, true, text);
            }
        }
    }

    /// Queues an operator command for the socket.
    pub fn command(&mut self, cmd: Command, now_s: f64) -> Sent {
        if !self.link.is_open() {
            if !matches!(cmd, Command::Teleop(_)) {
                self.note(
                    now_s,
                    true,
                    format!("{}: not sent, the link is down", cmd.describe()),
                );
            }
            return Sent::LinkDown;
        }
        if self.lease.holds() {
            // A later command: the grant was said with the answer before (or had none to go with).
            self.granted_note = None;
        }
        // Motion and mode commands need the lease: a free one is acquired first (the server
        // handles this connection's messages in order); another's is not taken without asking.
        if !matches!(cmd, Command::Stop | Command::Estop)
            && let Gate::HeldBy(_) = self.lease_for(&cmd.describe(), now_s)
        {
            return Sent::Watching;
        }
        // Teleop goals stream at 20 Hz and carry no id: a refusal is named "command".
        let id = if matches!(cmd, Command::Teleop(_)) {
            None
        } else {
            Some(self.remember(cmd.describe()))
        };
        let msg = match cmd {
            // Goals out of reach go to the closest reachable point (a click never dead-ends, a
            // drag that leaves the region slides along its boundary).
            Command::Goal([x_m, y_m]) => ClientMsg::Goal {
                x_m,
                y_m,
                clamp: true,
                id,
            },
            Command::Teleop([x_m, y_m]) => ClientMsg::TeleopGoal {
                x_m,
                y_m,
                clamp: true,
                id,
            },
            Command::Stop => ClientMsg::Stop { id },
            Command::Estop => ClientMsg::Estop { id },
            Command::Reset => ClientMsg::Reset { id },
            Command::Controller(kind) => ClientMsg::SetController { kind, id },
        };
        self.outbox.push(msg);
        Sent::Queued
    }

    /// A new message id, remembered as `what` to name its answer.
    fn remember(&mut self, what: String) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        if self.pending.len() == PENDING_IDS {
            self.pending.pop_front();
        }
        self.pending.push_back((id, what));
        id
    }

    /// What a REST command `what` of the operator (payload, replay control) needs first: a free
    /// lease is acquired over the socket (the command waits for the grant), another's refused
    /// with a notice.
    pub fn lease_for(&mut self, what: &str, now_s: f64) -> Gate {
        let gate = self.lease.gate();
        match &gate {
            Gate::Send => {}
            Gate::AcquireFirst => {
                let id = self.remember("took the free lease".into());
                self.outbox.push(ClientMsg::LeaseAcquire {
                    client: self.client.clone(),
                    id: Some(id),
                });
            }
            Gate::HeldBy(holder) => self.note(
                now_s,
                true,
                format!("{what}: not sent, {holder} has control (Take control to command)"),
            ),
        }
        gate
    }

    /// The operator takes control: the lease, from its holder if need be.
    pub fn take_control(&mut self, now_s: f64) {
        if !self.link.is_open() {
            self.note(
                now_s,
                true,
                "take control: not sent, the link is down".into(),
            );
            return;
        }
        self.lease.take();
        let id = self.remember("take control".into());
        self.outbox.push(ClientMsg::LeaseTake {
            client: self.client.clone(),
            id: Some(id),
        });
    }

    /// The operator gives control back: the lease is returned.
    pub fn release_control(&mut self, now_s: f64) {
        if !self.lease.holds() {
            return;
        }
        self.lease.released();
        let id = self.remember("release".into());
        self.outbox.push(ClientMsg::LeaseRelease { id: Some(id) });
        self.note(now_s, false, "released control: watching".into());
    }

    /// Queues a message the link wants sent (subscription, ping).
    pub fn queue(&mut self, msg: ClientMsg) {
        self.outbox.push(msg);
    }

    /// Everything queued for the socket, oldest first.
    pub fn take_outbox(&mut self) -> Vec<ClientMsg> {
        std::mem::take(&mut self.outbox)
    }

    /// The socket went away: whatever was queued is dropped (a goal must not fire minutes later
    /// on reconnect) and the operator is told.
    pub fn link_lost(&mut self, now_s: f64, reason: &str) {
        self.link.closed(now_s, reason);
        self.lease.link_lost();
        let dropped = std::mem::take(&mut self.outbox)
            .into_iter()
            .filter(|m| {
                !matches!(
                    m,
                    ClientMsg::Ping { .. }
                        | ClientMsg::Subscribe { .. }
                        | ClientMsg::LeaseRetain { .. }
                )
            })
            .count();
        if dropped > 0 {
            self.note(
                now_s,
                true,
                format!("link lost, {dropped} command(s) not sent"),
            );
        }
        self.pending.clear();
    }

    /// An answer to `GET /api/ik` for `target_m` arrived with HTTP `status` and `body`.
    pub fn ik_answer(&mut self, target_m: [f64; 2], status: u16, body: &str) {
        self.preview = Some(Preview::from_ik_answer(target_m, status, body));
    }

    /// Whether to ask for the workspace now (`GET /api/workspace`): when the server announced a
    /// new one or a connection began, and at most every [`WORKSPACE_RETRY_S`] while the one shown
    /// is for another payload than the state's (or none is); one request at a time. True means
    /// the caller sends it and passes the answer to [`Self::workspace_answer`].
    pub fn workspace_request(&mut self, now_s: f64) -> bool {
        if self.workspace_in_flight || self.arm.is_none() {
            return false;
        }
        let other_payload = match (&self.workspace, &self.state) {
            (Some(w), Some(s)) => w.payload_kg != s.payload_kg,
            (None, _) => true,
            (Some(_), None) => false,
        };
        let retry = self
            .workspace_asked_s
            .is_none_or(|t| now_s - t >= WORKSPACE_RETRY_S || now_s < t);
        let wanted = self.workspace_due || (other_payload && retry);
        if wanted {
            self.workspace_due = false;
            self.workspace_in_flight = true;
            self.workspace_asked_s = Some(now_s);
        }
        wanted
    }

    /// An answer to `GET /api/workspace` arrived with HTTP `status` and `body`; an unreadable one
    /// keeps the region shown and says why.
    pub fn workspace_answer(&mut self, status: u16, body: &str, now_s: f64) {
        self.workspace_in_flight = false;
        let answer = (status == 200)
            .then(|| serde_json::from_str::<WorkspaceAnswer>(body).ok())
            .flatten();
        match answer {
            Some(a) => {
                self.workspace = Some(Workspace {
                    payload_kg: a.payload_kg,
                    region: Region {
                        polygons: a.polygons,
                        area_m2: a.area_m2,
                    },
                });
            }
            None => self.note(
                now_s,
                true,
                format!("the reachable region could not be read (HTTP {status})"),
            ),
        }
    }

    /// An answer to `GET` or `PUT /api/payload` arrived; a refusal is shown with the server's
    /// reason.
    pub fn payload_answer(&mut self, status: u16, body: &str, now_s: f64) {
        if status == 200
            && let Ok(a) = serde_json::from_str::<PayloadAnswer>(body)
        {
            self.payload = Some(a);
            return;
        }
        let why = serde_json::from_str::<ErrorBody>(body).map_or_else(
            |_| format!("HTTP {status}"),
            |b| format!("{}: {}", b.error.code, b.error.message),
        );
        self.note(now_s, true, format!("payload refused ({why})"));
    }

    /// A notice for the operator.
    pub fn note(&mut self, now_s: f64, error: bool, text: String) {
        self.notice = Some(Notice {
            text,
            error,
            at_s: now_s,
        });
    }

    fn take_pending(&mut self, id: u64) -> Option<String> {
        let i = self.pending.iter().position(|(p, _)| *p == id)?;
        self.pending.remove(i).map(|(_, what)| what)
    }

    /// Joint positions (base first, tool last) of the measured arm, m.
    pub fn arm_points_m(&self) -> Option<Vec<[f64; 2]>> {
        self.points_for(&self.state.as_ref()?.q_rad)
    }

    /// Joint positions of the reference (the ghost), m.
    pub fn ref_points_m(&self) -> Option<Vec<[f64; 2]>> {
        self.points_for(&self.state.as_ref()?.q_ref_rad)
    }

    /// Joint positions of the IK preview, m.
    pub fn preview_points_m(&self) -> Option<Vec<[f64; 2]>> {
        match self.preview.as_ref()? {
            Preview::Reachable { q_rad, .. } => self.points_for(q_rad),
            Preview::Unreachable { .. } => None,
        }
    }

    /// Joint positions for angles `q_rad`, m; `None` if they do not fit the arm.
    pub fn points_for(&self, q_rad: &[f64]) -> Option<Vec<[f64; 2]>> {
        let chain = &self.arm.as_ref()?.chain;
        if q_rad.len() != chain.n() || q_rad.iter().any(|q| !q.is_finite()) {
            return None;
        }
        Some(
            chain
                .joint_positions(q_rad)
                .iter()
                .map(|p| [p.x, p.y])
                .collect(),
        )
    }

    /// Per joint: the margin to the current limits (0..=1).
    pub fn margins(&self) -> Vec<f64> {
        let Some(s) = &self.state else {
            return Vec::new();
        };
        s.q_rad
            .iter()
            .zip(&s.q_limit_rad)
            .map(|(q, lim)| view::margin(*q, *lim))
            .collect()
    }
}

/// The event line of a lease change.
fn lease_line(holder: Option<&str>, previous: Option<&str>, reason: LeaseReason) -> String {
    match (reason, holder, previous) {
        (LeaseReason::Taken, Some(h), Some(p)) => format!("control: {h} took it from {p}"),
        (_, Some(h), _) => format!("control: {h}"),
        (LeaseReason::Expired, None, Some(p)) => format!("control: free ({p}'s lease went stale)"),
        (LeaseReason::Disconnected, None, Some(p)) => format!("control: free ({p} left)"),
        (_, None, Some(p)) => format!("control: free ({p} released it)"),
        (_, None, None) => "control: free".into(),
    }
}

/// What the notice line says about a refused command, from its code and structured fields: an
/// unreachable goal names the closest reachable point (the server's message says the same in
/// words); every other refusal shows the server's message.
fn refusal_text(what: &str, code: ErrorCode, message: &str, closest_m: Option<[f64; 2]>) -> String {
    match (code, closest_m) {
        (ErrorCode::Unreachable, Some([x, y])) => format!(
            "{what} refused ({code}): closest reachable point ({:.0}, {:.0}) mm",
            x * 1e3,
            y * 1e3
        ),
        _ => format!("{what} refused ({code}): {message}"),
    }
}

#[cfg(test)]
mod tests;
