//! A hold near the current limits on the default truth plant (the browser drag test's clamped goal
//! for the pointer (0.12, 0.36) m, tests/e2e/workspace.test.js): the true tool rests within 2 mm
//! of the goal. There joint 1's static error is above the P cap, where an integrator that only
//! works inside the cap leaves the tool 11.5 mm away.
#![allow(missing_docs, clippy::unwrap_used)]
use pneumarm::config::ArmConfig;
use pneumarm::control::proposed::ProposedController;
use pneumarm::control::{Controller, Reference};
use pneumarm::nominal::NominalModel;
use pneumarm::sim::Simulator;

#[test]
fn the_proposed_controller_holds_a_goal_next_to_the_limits() {
    let cfg = ArmConfig::builtin().unwrap();
    let model = NominalModel::from_config(&cfg).unwrap();
    // The adaptive IK's answer for the tool at (0.16440, 0.42757) m, 3 mm inside the region.
    let goal = [
        0.49181696797,
        -0.14487750919,
        -0.44116906514,
        -0.44898103061,
        -0.46881766828,
        -0.48664981493,
    ];
    let want = model.chain().forward(&goal);
    let mut sim = Simulator::new(&cfg, 1).unwrap();
    let mut c = ProposedController::new(model.clone(), &cfg.control, cfg.sim.fast);
    let dt_s = 0.002;
    let mut worst_m: f64 = 0.0;
    for k in 0..7500 {
        let t_s = k as f64 * dt_s;
        let f = (t_s / 4.0).min(1.0);
        let r = Reference {
            q_rad: goal.iter().map(|g| g * f).collect(),
        };
        let cmd = c.step(dt_s, &sim.measurement(), &r);
        sim.step(dt_s, &cmd).unwrap();
        if t_s > 10.0 {
            let tool = model.chain().forward(sim.true_angles_rad());
            worst_m = worst_m.max((tool.x - want.x).hypot(tool.y - want.y));
        }
    }
    eprintln!(
        "# figure: the tool rests at most {:.2} mm from the goal",
        worst_m * 1e3
    );
    assert!(
        worst_m < 0.002,
        "the tool rests {:.1} mm from the goal",
        worst_m * 1e3
    );
}
