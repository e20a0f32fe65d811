use super::baseline::BaselineController;
use super::proposed::{Features, ProposedController};
use super::*;
use crate::config::ArmConfig;
use crate::protocol::ControllerKind;

fn setup() -> (ArmConfig, NominalModel) {
    let cfg = ArmConfig::builtin().unwrap();
    let model = NominalModel::from_config(&cfg).unwrap();
    (cfg, model)
}

fn meas(q: &[f64]) -> Measurement {
    Measurement {
        q_rad: q.iter().copied().collect(),
        qd_rad_s: std::iter::repeat_n(0.0, q.len()).collect(),
        pressure_pa: std::iter::repeat_n([0.0, 0.0], q.len()).collect(),
    }
}

fn reference(q: &[f64]) -> Reference {
    Reference {
        q_rad: q.iter().copied().collect(),
    }
}

fn controllers(cfg: &ArmConfig, model: &NominalModel) -> Vec<Box<dyn Controller>> {
    vec![
        Box::new(BaselineController::new(model.clone(), &cfg.control)),
        Box::new(ProposedController::new(
            model.clone(),
            &cfg.control,
            cfg.sim.fast,
        )),
    ]
}

#[test]
fn outputs_stay_in_the_working_pressures() {
    let (cfg, model) = setup();
    let p_max = model.p_max_pa();
    for mut c in controllers(&cfg, &model) {
        for k in 0..2000 {
            let q = if k % 400 < 200 { 0.5 } else { -0.5 };
            let cmd = c.step(0.002, &meas(&[q; 6]), &reference(&[-q; 6]));
            for &[p1, p2] in &cmd.pressure_pa {
                assert!((0.0..=p_max).contains(&p1) && (0.0..=p_max).contains(&p2));
            }
        }
    }
}

#[test]
fn integrators_do_not_wind_up_while_saturated() {
    let (cfg, model) = setup();
    // A frozen arm far from its reference: the output saturates and stays so.
    let mut b = BaselineController::new(model.clone(), &cfg.control);
    // Gains whose P part alone does not saturate, so the integrator has to stop by itself.
    let gains = crate::config::gains::BaselineGains {
        kp_pa_per_rad: crate::config::gains::PerJoint::all(1e5),
        ki_pa_per_rad_s: crate::config::gains::PerJoint::all(1e5),
        kd_pa_per_rad_s: crate::config::gains::PerJoint::all(0.0),
    };
    b.set_gains(gains);
    let mut p = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
    let far = reference(&[0.4; 6]);
    for _ in 0..5000 {
        b.step(0.002, &meas(&[-0.4; 6]), &far);
        p.step(0.002, &meas(&[-0.4; 6]), &far);
    }
    let b_int = b.integral_pa()[0];
    let p_int = p.integral_nm()[0];
    for _ in 0..5000 {
        b.step(0.002, &meas(&[-0.4; 6]), &far);
        p.step(0.002, &meas(&[-0.4; 6]), &far);
    }
    assert_eq!(
        b.integral_pa()[0],
        b_int,
        "baseline integrator kept growing"
    );
    assert_eq!(
        p.integral_nm()[0],
        p_int,
        "proposed integrator kept growing"
    );
    // The integrator holds only what reaching saturation took: u = P_bias, with the error to
    // the reference as clamped into the current limits.
    let error_rad = clamp_reference(&model, &far.q_rad)[0] + 0.4;
    let u = gains.kp_pa_per_rad.get(0) * error_rad + b_int;
    assert!(
        (u - 0.5 * model.p_max_pa()).abs() < 0.01 * model.p_max_pa(),
        "u {u}"
    );
    // Once the error reverses, the output leaves saturation at once (no stored windup).
    let back = b.step(0.002, &meas(&[0.8; 6]), &reference(&[-0.4; 6]));
    assert!(back.pressure_pa[0][0] < model.p_max_pa() - 1_000.0);
}

#[test]
fn feedforward_alone_at_zero_error() {
    let (cfg, model) = setup();
    let mut p = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
    p.set_features(Features {
        delay: false,
        hysteresis: false,
        ..Features::default()
    });
    let q = [0.2, 0.1, -0.1, 0.05, 0.0, 0.1];
    let cmd = p.step(0.002, &meas(&q), &reference(&q));
    let tau = model.gravity_torque_nm(&q);
    for i in 0..6 {
        let ff = model.pressures_for_torque(i, q[i], tau[i]).unwrap();
        for m in 0..2 {
            assert!((cmd.pressure_pa[i][m] - ff[m]).abs() < 1e-6, "joint {i}");
        }
        // And the feed-forward holds the load on the nominal model.
        let t = model.joint_torque_nm(i, q[i], cmd.pressure_pa[i]);
        assert!((t - tau[i]).abs() < 1e-6);
    }
}

/// A 0.05 rad joint-1 step from rest at q = 0, 20 periods of 2 ms: the loop's ω and joint 1's
/// last command.
fn omega_and_joint_1_command_after_40_ms(p: &mut ProposedController) -> (f64, [f64; 2]) {
    let q = [0.0; 6];
    let target = reference(&[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let mut last = PressureCommand::default();
    for _ in 0..20 {
        last = p.step(0.002, &meas(&q), &target);
    }
    (p.design().omega_rad_s, last.pressure_pa[0])
}

#[test]
fn the_lag_share_moves_the_predictor_and_not_the_loop_bandwidth() {
    let (cfg, model) = setup();
    let run = |lag_share: f64| {
        let mut p = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
        p.set_gains(crate::config::gains::ProposedGains {
            lag_share,
            ..cfg.control.proposed
        });
        omega_and_joint_1_command_after_40_ms(&mut p)
    };
    let (w_full, p_full) = run(1.0);
    let (w_short, p_short) = run(0.3);
    // The bandwidth gain is in units of the measured lag: the loop's ω is the same.
    assert_eq!(w_full, w_short);
    // The predictor, running a shorter lag, expects the commands on their way to act sooner:
    // after the same 40 ms its command differs.
    assert_ne!(p_full, p_short);
}

#[test]
fn the_loop_latency_moves_the_predictor_and_not_the_loop_bandwidth() {
    let (cfg, model) = setup();
    let run = |periods: f64| {
        let mut control = cfg.control.clone();
        control.io_latency_periods = periods;
        let mut p = ProposedController::new(model.clone(), &control, cfg.sim.fast);
        omega_and_joint_1_command_after_40_ms(&mut p)
    };
    let (w_in_process, p_in_process) = run(0.5);
    let (w_bus, p_bus) = run(1.5);
    // ω = bandwidth / (the valves' mean dead time + mean lag): the latency is not in it, so a
    // loop over CAN runs at the bandwidth tuned in-process.
    let t = cfg.sim.fast.mean_delay_s() + cfg.sim.fast.mean_lag_s();
    assert!((w_in_process - cfg.control.proposed.bandwidth / t).abs() < 1e-9);
    assert_eq!(w_in_process, w_bus);
    // The predictor bridges the longer latency: after the same 40 ms its command differs.
    assert_ne!(p_in_process, p_bus);
}

#[test]
fn schedule_and_gains_move_the_right_muscle() {
    let (cfg, model) = setup();
    let mut p = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
    let q = [0.0; 6];
    let at = p.step(0.002, &meas(&q), &reference(&q));
    let mut p2 = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
    let up = p2.step(
        0.002,
        &meas(&q),
        &reference(&[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]),
    );
    // Towards +θ muscle 1 fills and muscle 2 empties.
    assert!(up.pressure_pa[0][0] > at.pressure_pa[0][0]);
    assert!(up.pressure_pa[0][1] < at.pressure_pa[0][1]);
}

#[test]
fn references_are_clamped_inside_the_limits() {
    let (_, model) = setup();
    let wanted = [1.5, -1.5, 0.0, 0.1, 0.0, 0.0];
    let clamped = clamp_reference(&model, &wanted);
    // The limits in force are those at the wanted pose (the fixed ones where it cannot be held).
    let lim = model.limits_rad(&wanted);
    assert!(lim[0][1] < 1.0 && lim[1][0] > -1.0);
    assert!((clamped[0] - lim[0][1]).abs() < 1e-12);
    assert!((clamped[1] - lim[1][0]).abs() < 1e-12);
    assert_eq!(clamped[3], 0.1);
}

#[test]
fn switching_is_bumpless() {
    let (cfg, _) = setup();
    for (from, to) in [
        (ControllerKind::Baseline, ControllerKind::Proposed),
        (ControllerKind::Proposed, ControllerKind::Baseline),
        (ControllerKind::Proposed, ControllerKind::Paper),
        (ControllerKind::Paper, ControllerKind::Baseline),
        (ControllerKind::Baseline, ControllerKind::Paper),
    ] {
        let mut set = ControllerSet::from_config(&cfg).unwrap();
        let q = [0.1, 0.05, 0.0, -0.05, 0.0, 0.02];
        let r = reference(&[0.15, 0.05, 0.0, -0.05, 0.0, 0.02]);
        let m = meas(&q);
        set.switch_to(from, &m, &r);
        let mut last = PressureCommand::default();
        for _ in 0..300 {
            last = set.step(0.002, &m, &r);
        }
        set.switch_to(to, &m, &r);
        assert_eq!(set.active(), to);
        let next = set.step(0.002, &m, &r);
        for (a, b) in last.pressure_pa.iter().zip(&next.pressure_pa) {
            for k in 0..2 {
                assert!(
                    (a[k] - b[k]).abs() < 2_000.0,
                    "{from:?}→{to:?}: {a:?} vs {b:?}"
                );
            }
        }
        // The difference from a fresh start is not small: without the hand-over it would jump.
        let mut fresh = ControllerSet::from_config(&cfg).unwrap();
        fresh.switch_to(to, &m, &r);
        let cold = fresh.step(0.002, &m, &r);
        let jump = last
            .pressure_pa
            .iter()
            .zip(&cold.pressure_pa)
            .map(|(a, b)| (a[0] - b[0]).abs().max((a[1] - b[1]).abs()))
            .fold(0.0, f64::max);
        assert!(jump > 5_000.0, "test needs a real hand-over, jump {jump}");
    }
}

#[test]
fn loop_design_follows_each_joints_inertia_and_stiffness() {
    let (cfg, model) = setup();
    let mut p = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
    let q = [0.0; 6];
    p.step(0.002, &meas(&q), &reference(&q));
    let d = p.design();
    let w2 = d.omega_rad_s * d.omega_rad_s;
    // Joint 1 is heavy: the loop needs far more stiffness than its muscles give, so the P term
    // adds most of it; joint 6 is light: its muscles alone are stiffer than the loop.
    assert!(d.mass[(0, 0)] * w2 > 3.0 * d.stiffness_nm_per_rad[0]);
    assert!(d.stiffness_nm_per_rad[5] > d.mass[(5, 5)] * w2);
    // The coupling term is the gravity Jacobian off its diagonal: symmetric, and negative on the
    // upright arm (the links above a joint lean with it).
    let jac = model.gravity_jacobian(&q);
    for i in 0..6 {
        assert_eq!(d.gravity_coupling[(i, i)], 0.0);
        for j in 0..6 {
            if i != j {
                assert!((d.gravity_coupling[(i, j)] - jac[(i, j)]).abs() < 1e-12);
                assert!(d.gravity_coupling[(i, j)] < 0.0);
                assert_eq!(d.gravity_coupling[(i, j)], d.gravity_coupling[(j, i)]);
            }
        }
    }
    // The integral is the same fraction of each joint's loop stiffness.
    let ratio = |i: usize| {
        d.ki_nm_per_rad_s[i] / (d.stiffness_nm_per_rad[i].max(d.mass[(i, i)] * w2) * d.omega_rad_s)
    };
    assert!(
        (ratio(0) - ratio(5)).abs() < 1e-9
            && (ratio(0) - cfg.control.proposed.integral).abs() < 1e-9
    );
    // The predictor's model matrix is the inverse of the design's mass matrix.
    let mut id = 0.0f64;
    for i in 0..6 {
        for j in 0..6 {
            let mut s = 0.0;
            for k in 0..6 {
                s += d.mass[(i, k)] * d.mass_inv[(k, j)];
            }
            id = id.max((s - if i == j { 1.0 } else { 0.0 }).abs());
        }
    }
    assert!(id < 1e-9, "M M⁻¹ − I = {id}");
}
