use crate::config::ArmConfig;
use crate::config::sim::{HysteresisModel, MuscleModel, PneumaticsModel, TruthConfig};

#[test]
fn the_shipped_truth_section_is_valid_and_the_default() {
    let cfg = ArmConfig::builtin().unwrap();
    cfg.sim.truth.validate().unwrap();
    assert_eq!(cfg.sim.truth, TruthConfig::default());
    assert_eq!(cfg.sim.truth.muscle, MuscleModel::Tondu);
    assert_eq!(cfg.sim.truth.hysteresis, HysteresisModel::Maxwell);
    assert_eq!(cfg.sim.truth.pneumatics, PneumaticsModel::Flow);
}

#[test]
fn bad_truth_values_name_the_key_and_value() {
    let mut t = TruthConfig::default();
    t.friction.static_nm = 0.001;
    let e = t.validate().unwrap_err().to_string();
    assert!(
        e.contains("sim.truth.friction.static_nm") && e.contains("0.001"),
        "{e}"
    );
    let mut t = TruthConfig::default();
    t.flow.slow.critical_ratio = 1.5;
    let e = t.validate().unwrap_err().to_string();
    assert!(
        e.contains("sim.truth.flow.slow.critical_ratio") && e.contains("1.5"),
        "{e}"
    );
    let text = crate::config::BUILTIN_ARM_TOML.replace("muscle = \"tondu\"", "muscle = \"hill\"");
    let e = ArmConfig::from_toml_str(&text).unwrap_err().to_string();
    assert!(e.contains("hill"), "{e}");
}
