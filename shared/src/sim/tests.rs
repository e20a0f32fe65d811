use super::*;
use crate::config::ArmConfig;

/// The plant equal to the nominal model: no mismatch, the nominal structure.
fn exact_cfg() -> ArmConfig {
    let mut cfg = ArmConfig::builtin().unwrap();
    cfg.sim.mismatch.enabled = false;
    cfg.sim.truth.muscle = crate::config::sim::MuscleModel::Fit;
    cfg.sim.truth.hysteresis = crate::config::sim::HysteresisModel::Play;
    cfg.sim.truth.pneumatics = crate::config::sim::PneumaticsModel::Lag;
    cfg.sim.truth.stribeck = false;
    cfg
}

fn quiet(cfg: &ArmConfig) -> SimOptions {
    SimOptions {
        sensor_noise: false,
        ..SimOptions::from_config(&cfg.sim)
    }
}

fn hold(sim: &mut Simulator, cmd: &PressureCommand, seconds: f64) {
    let steps = (seconds / 0.002).round() as usize;
    for _ in 0..steps {
        sim.step(0.002, cmd).unwrap();
    }
}

#[test]
fn energy_is_conserved_with_actuation_and_friction_off() {
    let mut cfg = exact_cfg();
    // Stops far out of the way: their stiff springs store energy too, but need a finer step.
    cfg.limits.mechanical_deg = vec![179.0];
    let opts = SimOptions {
        actuation: false,
        dissipation: false,
        ..quiet(&cfg)
    };
    let mut sim = Simulator::with_options(&cfg, 1, opts).unwrap();
    let q0 = [0.2, -0.1, 0.15, 0.1, -0.2, 0.1];
    sim.reset_to(&q0).unwrap();
    let energy = |s: &Simulator| {
        let st = s.true_state();
        dynamics::kinetic_energy_j(s.model().chain(), &s.bodies, &st.q_rad, &st.qd_rad_s)
            + dynamics::potential_energy_j(s.model().chain(), &s.bodies, &st.q_rad)
    };
    let e0 = energy(&sim);
    let cmd = PressureCommand {
        pressure_pa: std::iter::repeat_n([0.0, 0.0], 6).collect(),
    };
    let mut max_dev: f64 = 0.0;
    let mut max_ke: f64 = 0.0;
    for _ in 0..100 {
        sim.step(0.002, &cmd).unwrap();
        let st = sim.true_state();
        max_dev = max_dev.max((energy(&sim) - e0).abs());
        max_ke = max_ke.max(dynamics::kinetic_energy_j(
            sim.model().chain(),
            &sim.bodies,
            &st.q_rad,
            &st.qd_rad_s,
        ));
    }
    assert!(max_ke > 1e-3, "the unactuated arm must fall, KE {max_ke}");
    assert!(
        max_dev < 1e-6 * max_ke.max(1e-3) + 1e-9,
        "drift {max_dev} J of KE {max_ke} J"
    );
}

#[test]
fn static_equilibrium_matches_the_torque_model() {
    // With plant = model, the feed-forward pair of docs/design.md §2.5 for τ_req(q) holds the arm
    // at q.
    let cfg = exact_cfg();
    let mut sim = Simulator::with_options(&cfg, 2, quiet(&cfg)).unwrap();
    let q0 = [0.25, 0.1, -0.15, 0.2, 0.05, -0.1];
    let cmd = sim.reset_to(&q0).unwrap();
    hold(&mut sim, &cmd, 3.0);
    let st = sim.true_state();
    for i in 0..6 {
        assert!(
            (st.q_rad[i] - q0[i]).abs() < 2e-3,
            "joint {}: {} vs {}",
            i + 1,
            st.q_rad[i],
            q0[i]
        );
    }
    // And the muscles' net torque equals the gravity load at the settled pose.
    let tau = sim.model().gravity_torque_nm(&st.q_rad);
    for i in 0..6 {
        let t = sim
            .model()
            .joint_torque_nm(i, st.q_rad[i], st.pressure_pa[i]);
        assert!(
            (t - tau[i]).abs() < 1e-3 + 0.01 * tau[i].abs(),
            "joint {}",
            i + 1
        );
    }
}

#[test]
fn mismatch_moves_the_equilibrium() {
    let cfg = ArmConfig::builtin().unwrap();
    let mut sim = Simulator::with_options(&cfg, 3, quiet(&cfg)).unwrap();
    let q0 = [0.3, 0.1, 0.1, 0.1, 0.0, 0.0];
    let cmd = sim.reset_to(&q0).unwrap();
    hold(&mut sim, &cmd, 3.0);
    let dq = (sim.true_state().q_rad[0] - q0[0]).abs();
    assert!(
        dq > 2e-3,
        "a heavier, weaker plant sags under the nominal feed-forward: {dq}"
    );
}

fn pressure_step_times(preset: ValvePreset) -> (f64, f64) {
    let cfg = exact_cfg();
    let opts = SimOptions {
        valves: preset,
        ..quiet(&cfg)
    };
    let mut sim = Simulator::with_options(&cfg, 4, opts).unwrap();
    let mut cmd = sim.reset_to(&[0.0; 6]).unwrap();
    let p0 = cmd.pressure_pa[2][0];
    let target = p0 + 100_000.0;
    cmd.pressure_pa[2][0] = target;
    let (mut t_move, mut t63) = (f64::NAN, f64::NAN);
    for k in 1..2000 {
        sim.step(0.0005, &cmd).unwrap();
        let p = sim.measurement().pressure_pa[2][0];
        let t = k as f64 * 0.0005;
        if t_move.is_nan() && p > p0 + 1.0 {
            t_move = t;
        }
        if t63.is_nan() && p >= p0 + 100_000.0 * (1.0 - (-1.0f64).exp()) {
            t63 = t;
        }
    }
    (t_move, t63)
}

#[test]
fn pressure_step_shows_the_configured_delay_and_lag() {
    let cfg = ArmConfig::builtin().unwrap();
    for preset in [ValvePreset::Fast, ValvePreset::Slow] {
        let timing = cfg.sim.timing(preset);
        let (t_move, t63) = pressure_step_times(preset);
        assert!(
            (t_move - timing.inflate_delay_s).abs() < 1.1e-3,
            "{preset:?}: moved at {t_move}"
        );
        let expect = timing.inflate_delay_s + timing.inflate_lag_s;
        assert!(
            (t63 - expect).abs() < 1.1e-3,
            "{preset:?}: 63 % at {t63}, want {expect}"
        );
    }
}

#[test]
fn same_seed_same_run_and_noise_is_there() {
    let cfg = ArmConfig::builtin().unwrap();
    let run = |seed| {
        let mut sim = Simulator::new(&cfg, seed).unwrap();
        let cmd = sim.reset_to(&[0.1; 6]).unwrap();
        hold(&mut sim, &cmd, 0.2);
        sim.measurement()
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
fn bad_input_is_an_error() {
    let cfg = ArmConfig::builtin().unwrap();
    let mut sim = Simulator::new(&cfg, 0).unwrap();
    assert!(sim.step(0.002, &PressureCommand::default()).is_err());
    let mut cmd = sim.reset_to(&[0.0; 6]).unwrap();
    assert!(sim.step(f64::NAN, &cmd).is_err());
    cmd.pressure_pa[0][1] = f64::INFINITY;
    assert!(sim.step(0.002, &cmd).is_err());
    assert!(sim.reset_to(&[0.0; 5]).is_err());
}

#[test]
fn hysteresis_offsets_long_sweeps_and_keeps_small_reversals_live() {
    let mut h = PlayStack::new(15_600.0, 0.0);
    let mut eff = 0.0f64;
    for k in 0..=300 {
        eff = h.update(f64::from(k) * 1_000.0);
    }
    // After a long rise the muscle acts 15.6 kPa low, as Hunt's model says.
    assert!((eff - (300_000.0 - 15_600.0)).abs() < 1.0, "{eff}");
    // A 6 kPa reversal already moves the effective pressure (a pure play of that width would not).
    let back = h.update(294_000.0);
    assert!(back < eff - 500.0, "{back} vs {eff}");
    for k in (100..=300).rev() {
        eff = h.update(f64::from(k) * 1_000.0);
    }
    assert!((eff - (100_000.0 + 15_600.0)).abs() < 1.0, "{eff}");
}

/// The truth plant's flow model: a 1 bar step starts after the configured dead time and reaches
/// 63 % within a few lags of the preset (the flow, not a lag constant, sets it), slower on the
/// slow rig.
#[test]
fn the_flow_model_shows_the_dead_time_and_a_flow_limited_rise() {
    let cfg = ArmConfig::builtin().unwrap();
    assert_eq!(
        cfg.sim.truth.pneumatics,
        crate::config::sim::PneumaticsModel::Flow
    );
    let mut rise = Vec::new();
    for preset in [ValvePreset::Fast, ValvePreset::Slow] {
        let opts = SimOptions {
            valves: preset,
            ..quiet(&cfg)
        };
        let mut sim = Simulator::with_options(&cfg, 4, opts).unwrap();
        let mut cmd = sim.reset_to(&[0.0; 6]).unwrap();
        let p0 = sim.true_state().pressure_pa[2][0];
        cmd.pressure_pa[2][0] = p0 + 100_000.0;
        let (mut t_move, mut t63) = (f64::NAN, f64::NAN);
        for k in 1..2000 {
            sim.step(0.0005, &cmd).unwrap();
            let p = sim.true_state().pressure_pa[2][0];
            let t = k as f64 * 0.0005;
            if t_move.is_nan() && p > p0 + 100.0 {
                t_move = t;
            }
            if t63.is_nan() && p >= p0 + 63_200.0 {
                t63 = t;
            }
        }
        let timing = cfg.sim.timing(preset);
        assert!(
            (t_move - timing.inflate_delay_s).abs() < 1.6e-3,
            "{preset:?}: moved at {t_move}"
        );
        let lag = t63 - timing.inflate_delay_s;
        assert!(
            lag > 0.2 * timing.inflate_lag_s && lag < 3.0 * timing.inflate_lag_s,
            "{preset:?}: 63 % {lag} s after the dead time (lag model {} s)",
            timing.inflate_lag_s
        );
        rise.push(lag);
    }
    assert!(rise[1] > 2.0 * rise[0], "{rise:?}");
}

/// On the truth plant a muscle's pressure moves when the arm moves (its volume changes), and
/// stiction holds a joint that the muscles barely push.
#[test]
fn truth_plant_pressure_follows_the_volume() {
    let cfg = ArmConfig::builtin().unwrap();
    let mut sim = Simulator::with_options(&cfg, 5, quiet(&cfg)).unwrap();
    let cmd = sim.reset_to(&[0.0; 6]).unwrap();
    // Push joint 6 by hand: set its state moving and watch the muscle pressures split.
    sim.qd[5] = 0.5;
    let before = sim.true_state().pressure_pa[5];
    sim.step(0.002, &cmd).unwrap();
    let after = sim.true_state().pressure_pa[5];
    // Muscle 1 contracts as θ grows (its volume grows: pressure falls), muscle 2 stretches.
    assert!(after[0] < before[0] - 50.0, "{before:?} → {after:?}");
    assert!(after[1] > before[1] + 50.0, "{before:?} → {after:?}");
}
