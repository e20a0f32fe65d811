//! The IK preview of the point under the pointer, read from the server's `GET /api/ik` answer.

use pneumarm::protocol::{ErrorBody, IkAnswer};

/// The IK preview of a hovered point.
#[derive(Debug, Clone, PartialEq)]
pub enum Preview {
    /// The server solved it: the arm would end in `q_rad`.
    Reachable {
        /// Hovered goal, m.
        target_m: [f64; 2],
        /// The solution, rad.
        q_rad: Vec<f64>,
    },
    /// Out of reach (or refused): why, and the closest reachable point if the server said.
    Unreachable {
        /// Hovered goal, m.
        target_m: [f64; 2],
        /// The server's reason.
        message: String,
        /// Closest reachable point, m.
        closest_m: Option<[f64; 2]>,
    },
}

impl Preview {
    /// The preview for `target_m` from an answer to `GET /api/ik` with HTTP `status` and `body`:
    /// a solution, or the server's reason (an unreadable answer is a reason too, never a panic).
    pub fn from_ik_answer(target_m: [f64; 2], status: u16, body: &str) -> Self {
        if status == 200 {
            match serde_json::from_str::<IkAnswer>(body) {
                Ok(a) => Preview::Reachable {
                    target_m,
                    q_rad: a.q_rad,
                },
                Err(e) => Preview::Unreachable {
                    target_m,
                    message: format!("unreadable IK answer: {e}"),
                    closest_m: None,
                },
            }
        } else {
            match serde_json::from_str::<ErrorBody>(body) {
                Ok(b) => Preview::Unreachable {
                    target_m,
                    message: b.error.message,
                    closest_m: b.error.closest_m,
                },
                Err(_) => Preview::Unreachable {
                    target_m,
                    message: format!("HTTP {status}"),
                    closest_m: None,
                },
            }
        }
    }

    /// The hovered goal this preview is for.
    pub fn target_m(&self) -> [f64; 2] {
        match self {
            Self::Reachable { target_m, .. } | Self::Unreachable { target_m, .. } => *target_m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn answers_become_previews() {
        let ok = Preview::from_ik_answer(
            [0.1, 0.25],
            200,
            r#"{"q_rad":[0.1,0.2],"q_limit_rad":[[-0.5,0.5],[-0.5,0.5]],"iterations":7}"#,
        );
        assert_eq!(
            ok,
            Preview::Reachable {
                target_m: [0.1, 0.25],
                q_rad: vec![0.1, 0.2]
            }
        );
        let garbled = Preview::from_ik_answer([0.1, 0.25], 200, "{}");
        assert!(
            matches!(&garbled, Preview::Unreachable { message, .. } if message.starts_with("unreadable IK answer")),
            "{garbled:?}"
        );
        assert_eq!(garbled.target_m(), [0.1, 0.25]);
    }
}
