//! What REST and WebSocket commands do, in one place: check values, plan off the loop thread
//! (`spawn_blocking`), hand the plan to the loop, map refusals to [`ApiError`]s.

use pneumarm::protocol::{GoalAccepted, IkAnswer, Mode};

use super::AppState;
use super::error::ApiError;
use crate::runtime::CommandKind;
use crate::runtime::planner::Plan;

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

/// Plans and starts a move of the tool to `(x_m, y_m)`.
pub async fn goal(
    state: &AppState,
    x_m: f64,
    y_m: f64,
    duration_s: Option<f64>,
) -> Result<GoalAccepted, ApiError> {
    finite("x_m", x_m)?;
    finite("y_m", y_m)?;
    refuse_if_latched(state)?;
    let planner = state.planner.clone();
    let q_ref = state.rt.snapshot().q_ref_rad;
    let plan = blocking(move || planner.plan_goal([x_m, y_m], duration_s, &q_ref)).await??;
    start(state, plan, Some([x_m, y_m])).await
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
    let accepted = GoalAccepted {
        duration_s: plan.duration_s,
        q_goal_rad: plan.q_goal_rad.to_vec(),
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

/// One teleop target.
pub async fn teleop(state: &AppState, x_m: f64, y_m: f64) -> Result<Mode, ApiError> {
    finite("x_m", x_m)?;
    finite("y_m", y_m)?;
    refuse_if_latched(state)?;
    let planner = state.planner.clone();
    let q_goal = blocking(move || planner.plan_teleop([x_m, y_m])).await??;
    Ok(state
        .rt
        .request(CommandKind::Teleop {
            q_goal_rad: q_goal,
            goal_m: [x_m, y_m],
        })
        .await?)
}

/// Stop, e-stop, reset or controller switch.
pub async fn simple(state: &AppState, kind: CommandKind) -> Result<Mode, ApiError> {
    refuse_in_replay(state)?;
    if matches!(
        kind,
        CommandKind::Stop | CommandKind::Estop | CommandKind::Reset
    ) {
        state.planner.end_teleop();
    }
    Ok(state.rt.request(kind).await?)
}

/// IK without motion: the adaptive solution (self-consistent with the load-dependent limits, the
/// same one a goal moves to) and the limits at it.
pub async fn ik(state: &AppState, x_m: f64, y_m: f64) -> Result<IkAnswer, ApiError> {
    finite("x_m", x_m)?;
    finite("y_m", y_m)?;
    let planner = state.planner.clone();
    let sol = blocking(move || planner.ik([x_m, y_m])).await??;
    Ok(IkAnswer {
        q_limit_rad: state.planner.limits_rad(&sol.q_rad).to_vec(),
        q_rad: sol.q_rad.to_vec(),
        iterations: sol.iterations,
    })
}

/// Checks the token for a command; `None` configured means open (loopback bind).
pub fn authorize(state: &AppState, given: Option<&str>) -> Result<(), ApiError> {
    match &state.token {
        None => Ok(()),
        Some(t) if given == Some(&**t) => Ok(()),
        Some(_) => Err(ApiError::unauthorized()),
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
