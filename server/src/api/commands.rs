//! What REST and WebSocket commands do, in one place: check values, plan off the loop thread
//! (`spawn_blocking`), hand the plan to the loop, map refusals to [`ApiError`]s.

use std::sync::Arc;

use pneumarm::protocol::{GoalAccepted, IkAnswer, Mode, PayloadAnswer};
use pneumarm::workspace::GOAL_INSET_M;

use super::AppState;
use super::error::ApiError;
use crate::runtime::payload::{Payloads, Workspace};
use crate::runtime::planner::{Plan, PlanError};
use crate::runtime::stop_lane::{Applied, LaneKind};
use crate::runtime::{CommandKind, SendError};

fn finite(name: &str, v: f64) -> Result<(), ApiError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ApiError::invalid(format!(
            "{name} = {v} is not a finite number"
        )))
    }
}

/// 409 `replay` while the server replays a recording: there is no arm to command.
pub fn refuse_in_replay(state: &AppState) -> Result<(), ApiError> {
    match &state.replay {
        None => Ok(()),
        Some(p) => Err(ApiError::new(
            axum::http::StatusCode::CONFLICT,
            pneumarm::protocol::ErrorCode::Replay,
            format!(
                "the server replays {} and takes no arm commands",
                p.status().path
            ),
        )),
    }
}

fn refuse_if_latched(state: &AppState) -> Result<(), ApiError> {
    refuse_in_replay(state)?;
    let mode = state.rt.snapshot().mode;
    if mode.is_latched() {
        return Err(
            crate::runtime::SendError::Refused(crate::runtime::Refusal::Latched(mode)).into(),
        );
    }
    Ok(())
}

async fn blocking<T: Send + 'static>(
    f: impl FnOnce() -> T + Send + 'static,
) -> Result<T, ApiError> {
    tokio::task::spawn_blocking(f)
        .await
        .map_err(|e| ApiError::internal(format!("planner task: {e}")))
}

/// Solves `target_m` with `solve`; where it is unreachable, the closest point of the reachable
/// region inset by [`GOAL_INSET_M`] is the answer: tried instead when `clamp`, else reported as
/// `closest_m`. Returns the result with the point it is for and whether that was moved.
fn clamped<T>(
    payloads: &Payloads,
    payload_kg: f64,
    target_m: [f64; 2],
    clamp: bool,
    solve: impl Fn([f64; 2]) -> Result<T, PlanError>,
) -> Result<(T, [f64; 2], bool), PlanError> {
    let closest = |e: PlanError| -> PlanError {
        match e {
            PlanError::Unreachable { closest_m } => PlanError::Unreachable {
                closest_m: payloads
                    .workspace(payload_kg)
                    .ok()
                    .and_then(|w: Arc<Workspace>| w.region.clamp(target_m, GOAL_INSET_M))
                    .unwrap_or(closest_m),
            },
            e => e,
        }
    };
    match solve(target_m) {
        Ok(t) => Ok((t, target_m, false)),
        Err(e @ PlanError::Unreachable { .. }) => match closest(e) {
            PlanError::Unreachable { closest_m } if clamp => solve(closest_m)
                .map(|t| (t, closest_m, true))
                .map_err(closest),
            e => Err(e),
        },
        Err(e) => Err(e),
    }
}

/// Plans and starts a move of the tool to `(x_m, y_m)` (with `clamp`, to the closest reachable
/// point when it is out of reach).
pub async fn goal(
    state: &AppState,
    x_m: f64,
    y_m: f64,
    duration_s: Option<f64>,
    clamp: bool,
) -> Result<GoalAccepted, ApiError> {
    finite("x_m", x_m)?;
    finite("y_m", y_m)?;
    refuse_if_latched(state)?;
    let planner = state.planner.clone();
    let payloads = state.payloads.clone();
    let snap = state.rt.snapshot();
    let (q_ref, payload_kg) = (snap.q_ref_rad, snap.payload_kg);
    let (plan, goal_m, was_clamped) = blocking(move || {
        clamped(&payloads, payload_kg, [x_m, y_m], clamp, |t| {
            planner.plan_goal(t, duration_s, &q_ref)
        })
    })
    .await??;
    let mut accepted = start(state, plan, Some(goal_m)).await?;
    accepted.clamped = was_clamped;
    Ok(accepted)
}

/// Plans and starts a joint move.
pub async fn joints(
    state: &AppState,
    q_rad: Vec<f64>,
    duration_s: Option<f64>,
) -> Result<GoalAccepted, ApiError> {
    refuse_if_latched(state)?;
    let planner = state.planner.clone();
    let q_ref = state.rt.snapshot().q_ref_rad;
    let plan = blocking(move || planner.plan_joints(&q_rad, duration_s, &q_ref)).await??;
    start(state, plan, None).await
}

async fn start(
    state: &AppState,
    plan: Plan,
    goal_m: Option<[f64; 2]>,
) -> Result<GoalAccepted, ApiError> {
    let tool = state.planner.chain().forward(&plan.q_goal_rad);
    let accepted = GoalAccepted {
        duration_s: plan.duration_s,
        q_goal_rad: plan.q_goal_rad.to_vec(),
        goal_m: goal_m.unwrap_or([tool.x, tool.y]),
        clamped: false,
    };
    state
        .rt
        .request(CommandKind::Move {
            plan: Box::new(plan),
            goal_m,
        })
        .await?;
    Ok(accepted)
}

/// One teleop target (with `clamp`, the closest reachable point when it is out of reach: a
/// drag that leaves the region slides along its boundary). Answers where the tool goes and
/// whether that was moved.
pub async fn teleop(
    state: &AppState,
    x_m: f64,
    y_m: f64,
    clamp: bool,
) -> Result<([f64; 2], bool), ApiError> {
    finite("x_m", x_m)?;
    finite("y_m", y_m)?;
    refuse_if_latched(state)?;
    let planner = state.planner.clone();
    let payloads = state.payloads.clone();
    let payload_kg = state.rt.snapshot().payload_kg;
    let (q_goal, goal_m, was_clamped) = blocking(move || {
        clamped(&payloads, payload_kg, [x_m, y_m], clamp, |t| {
            planner.plan_teleop(t)
        })
    })
    .await??;
    state
        .rt
        .request(CommandKind::Teleop {
            q_goal_rad: q_goal,
            goal_m,
        })
        .await?;
    Ok((goal_m, was_clamped))
}

/// The payload now carried and the bound a new one must keep.
pub fn payload(state: &AppState) -> PayloadAnswer {
    PayloadAnswer {
        mass_kg: state.rt.snapshot().payload_kg,
        max_kg: state.payloads.max_kg(),
    }
}

/// The `mass_kg` of a `PUT /api/payload` body: a number in 0 ..= `max_kg`, else 422 naming the
/// bound (whatever was wrong: missing, not a number, negative, too large, unknown fields).
pub fn payload_mass(body: &serde_json::Value, max_kg: f64) -> Result<f64, ApiError> {
    let bound = format!("mass_kg must be a number in [0, max_kg = {max_kg}] kg");
    let obj = body.as_object().ok_or_else(|| {
        ApiError::invalid(format!("the body must be {{\"mass_kg\": m}}: {bound}"))
    })?;
    if let Some(k) = obj.keys().find(|k| *k != "mass_kg") {
        return Err(ApiError::invalid(format!("unknown field `{k}`: {bound}")));
    }
    let m = obj
        .get("mass_kg")
        .ok_or_else(|| ApiError::invalid(format!("missing mass_kg: {bound}")))?;
    let kg = m
        .as_f64()
        .ok_or_else(|| ApiError::invalid(format!("mass_kg = {m}: {bound}")))?;
    if !(kg.is_finite() && (0.0..=max_kg).contains(&kg)) {
        return Err(ApiError::invalid(format!("mass_kg = {kg}: {bound}")));
    }
    Ok(kg)
}

/// Carries `mass_kg` at the tool from now on: at rest only (409 `moving`), and only if the pose
/// stays inside the new limits (422 naming the joint); nothing changes otherwise. The limits,
/// controllers, plant and planner change together, the workspace is computed first, and clients
/// hear of it through the `workspace` event.
pub async fn set_payload(state: &AppState, mass_kg: f64) -> Result<PayloadAnswer, ApiError> {
    let mode = state.rt.snapshot().mode;
    if matches!(mode, Mode::Moving | Mode::Teleop) {
        return Err(SendError::Refused(crate::runtime::Refusal::Moving(mode)).into());
    }
    let _one_at_a_time = state.payloads.change.lock().await;
    let payloads = state.payloads.clone();
    let (model, change) = blocking(move || payloads.build(mass_kg))
        .await?
        .map_err(ApiError::invalid)?;
    state
        .rt
        .request(CommandKind::SetPayload(Box::new(change)))
        .await?;
    state.planner.set_model(model);
    Ok(PayloadAnswer {
        mass_kg,
        max_kg: state.payloads.max_kg(),
    })
}

/// The reachable workspace for the payload carried now (computed once per payload, then cached).
pub async fn workspace(state: &AppState) -> Result<Arc<Workspace>, ApiError> {
    let payload_kg = state.rt.snapshot().payload_kg;
    let payloads = state.payloads.clone();
    blocking(move || payloads.workspace(payload_kg))
        .await?
        .map_err(|e| ApiError::internal(e.to_string()))
}

/// Precomputes the workspace of the payload carried now on a thread of its own, so the first
/// `GET /api/workspace` is answered from the cache.
pub fn warm_workspace(payloads: Arc<Payloads>, payload_kg: f64) {
    let spawned = std::thread::Builder::new()
        .name("workspace".into())
        .spawn(move || {
            if let Err(e) = payloads.workspace(payload_kg) {
                tracing::warn!("workspace for {payload_kg} kg: {e}");
            }
        });
    if let Err(e) = spawned {
        tracing::warn!("workspace thread: {e}");
    }
}

/// Reset or controller switch (stop and e-stop take [`stop_now`]).
pub async fn simple(state: &AppState, kind: CommandKind) -> Result<Mode, ApiError> {
    refuse_in_replay(state)?;
    if kind == CommandKind::Reset {
        state.planner.end_teleop();
    }
    Ok(state.rt.request(kind).await?)
}

/// Stop or e-stop through the loop's stop lane (never behind the command queue, never `busy`):
/// the mode after it and the loop's time it was applied at, and the request's arrival time
/// (logged together).
pub async fn stop_now(state: &AppState, kind: LaneKind) -> Result<(Applied, f64), ApiError> {
    let arrival_s = state.now_s();
    refuse_in_replay(state)?;
    let applied = state.rt.stop_now(kind).await;
    state.planner.end_teleop();
    match &applied {
        Ok(a) => tracing::info!(
            ?kind,
            arrival_s,
            applied_time_s = a.time_s,
            mode = ?a.mode,
            "stop lane: applied"
        ),
        Err(e) => tracing::error!(?kind, arrival_s, "stop lane: {e}"),
    }
    Ok((applied?, arrival_s))
}

/// IK without motion: the adaptive solution (self-consistent with the load-dependent limits, the
/// same one a goal moves to) and the limits at it.
pub async fn ik(state: &AppState, x_m: f64, y_m: f64) -> Result<IkAnswer, ApiError> {
    finite("x_m", x_m)?;
    finite("y_m", y_m)?;
    let planner = state.planner.clone();
    let payloads = state.payloads.clone();
    let payload_kg = state.rt.snapshot().payload_kg;
    // An unreachable point's `closest_m` is where a clamped goal would go (the console's preview
    // shows it before the click).
    let (sol, _, _) =
        blocking(move || clamped(&payloads, payload_kg, [x_m, y_m], false, |t| planner.ik(t)))
            .await??;
    Ok(IkAnswer {
        q_limit_rad: state.planner.limits_rad(&sol.q_rad).to_vec(),
        q_rad: sol.q_rad.to_vec(),
        iterations: sol.iterations,
    })
}

/// Checks the token for a command; `None` configured means open (loopback bind). Compared in
/// constant time, so the answer's timing tells nothing about how much of a guess was right.
pub fn authorize(state: &AppState, given: Option<&str>) -> Result<(), ApiError> {
    use subtle::ConstantTimeEq;
    match (&state.token, given) {
        (None, _) => Ok(()),
        (Some(t), Some(g)) if bool::from(g.as_bytes().ct_eq(t.as_bytes())) => Ok(()),
        (Some(_), _) => Err(ApiError::unauthorized()),
    }
}

/// 422 when `rate_hz` is outside what a subscriber may ask for.
pub fn check_subscribe_rate(rate_hz: f64) -> Result<f64, ApiError> {
    if rate_hz.is_finite() && (1.0..=100.0).contains(&rate_hz) {
        Ok(rate_hz)
    } else {
        Err(ApiError::invalid(format!(
            "rate_hz = {rate_hz} must be in 1..=100"
        )))
    }
}
