//! What the operator can ask for, and whether it went out.

use pneumarm::protocol::ControllerKind;

use crate::status::controller_name;

/// What the operator asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// Move the tool to a goal, m.
    Goal([f64; 2]),
    /// One goal of a drag's teleop stream, m.
    Teleop([f64; 2]),
    /// Protective stop.
    Stop,
    /// Emergency stop.
    Estop,
    /// Clear a latch.
    Reset,
    /// Choose the controller.
    Controller(ControllerKind),
}

impl Command {
    /// How the operator's notice names it.
    pub fn describe(self) -> String {
        match self {
            Self::Goal([x, y]) => format!("goal ({:.0}, {:.0}) mm", x * 1e3, y * 1e3),
            Self::Teleop(_) => "teleop".into(),
            Self::Stop => "stop".into(),
            Self::Estop => "e-stop".into(),
            Self::Reset => "reset".into(),
            Self::Controller(k) => format!("controller {}", controller_name(k)),
        }
    }
}

/// Whether a command went into the outbox.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sent {
    /// Queued for the socket.
    Queued,
    /// Not sent: the link is down (the caller may use the REST fallback for e-stop).
    LinkDown,
    /// Not sent: another client holds the operator lease (the console watches).
    Watching,
}
