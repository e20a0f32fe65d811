//! The numbers behind the paper's Figs. 6, 7, 8 and 9 for a configured arm; the server draws them.
//! Angles in rad, torques in N·m, pressures in Pa.

use super::{LimitError, LoadLimits, TorqueSurface};
use crate::kinematics::Chain;

/// A polyline `(x, y)`.
pub type Polyline = Vec<[f64; 2]>;

/// Fig. 6: Φ(θ, P) along θ for one pressure, split where it leaves the working area.
#[derive(Debug, Clone, PartialEq)]
pub struct Isobar {
    /// The pressure, Pa.
    pub pressure_pa: f64,
    /// Pieces of (θ, Φ) inside the working area.
    pub pieces: Vec<Polyline>,
}

/// Φ(θ, P) of muscle 1 for each pressure, sampled at `samples` angles over the joint's range.
pub fn surface_isobars(
    surface: &TorqueSurface,
    pressures_pa: &[f64],
    samples: usize,
) -> Vec<Isobar> {
    let half = surface.half_range_rad();
    let n = samples.max(2);
    pressures_pa
        .iter()
        .map(|&p| {
            let mut pieces: Vec<Polyline> = Vec::new();
            let mut current: Polyline = Vec::new();
            for k in 0..n {
                let theta = -half + 2.0 * half * k as f64 / (n - 1) as f64;
                match surface.phi_nm(theta, p) {
                    Some(phi) => current.push([theta, phi]),
                    None if !current.is_empty() => pieces.push(std::mem::take(&mut current)),
                    None => {}
                }
            }
            if !current.is_empty() {
                pieces.push(current);
            }
            Isobar {
                pressure_pa: p,
                pieces,
            }
        })
        .collect()
}

/// Fig. 7: at one angle θ, each muscle's torque against its pressure (τ_θ(P) = Φ(θ, P) for
/// muscle 1, τ_−θ(P) = Φ(−θ, P) for muscle 2), and the minimal-pressure pair that holds a torque.
#[derive(Debug, Clone, PartialEq)]
pub struct PressureSegments {
    /// The angle, rad.
    pub theta_rad: f64,
    /// The torque the pair must hold, τ_θ(P_1) − τ_−θ(P_2), N·m.
    pub torque_nm: f64,
    /// Muscle 1's (P, τ_θ(P)) inside its working area, pressures from 0 to p_max.
    pub muscle1: Polyline,
    /// Muscle 2's (P, τ_−θ(P)) inside its working area.
    pub muscle2: Polyline,
    /// The minimal-pressure pair `[P_1, P_2]`, Pa (`pressures_for_torque`).
    pub pair_pa: [f64; 2],
    /// The torques each muscle gives at that pair, `[τ_θ(P_1), τ_−θ(P_2)]`, N·m.
    pub pair_nm: [f64; 2],
    /// Which muscle (0 or 1) the pair leaves at its floor: the antagonist.
    pub antagonist: usize,
}

impl PressureSegments {
    /// Another pair holding the same torque, with the antagonist (the muscle at its floor in the
    /// minimal pair) at `antagonist_pa` instead; `None` below that floor or if the agonist would
    /// need more than p_max.
    pub fn pair_with_antagonist_at(
        &self,
        surface: &TorqueSurface,
        antagonist_pa: f64,
    ) -> Option<[f64; 2]> {
        let joint = surface.joint();
        let muscle = joint.muscle();
        let [k1, k2] = joint.contractions(self.theta_rad);
        let [d1, d2] = joint.lever_arms_m(self.theta_rad);
        let floor = surface.floor_pressures_pa(self.theta_rad)?;
        if antagonist_pa < floor[self.antagonist] {
            return None;
        }
        let pair = if self.antagonist == 1 {
            let t2 = muscle.force_n(antagonist_pa, k2) * d2;
            [
                muscle.pressure_for_force_pa((self.torque_nm + t2) / d1, k1)?,
                antagonist_pa,
            ]
        } else {
            let t1 = muscle.force_n(antagonist_pa, k1) * d1;
            [
                antagonist_pa,
                muscle.pressure_for_force_pa((t1 - self.torque_nm) / d2, k2)?,
            ]
        };
        (pair[0] <= muscle.p_max_pa() && pair[1] <= muscle.p_max_pa()).then_some(pair)
    }
}

/// Samples Fig. 7 at θ for `torque_nm`, `samples` pressures from 0 to p_max per muscle.
pub fn pressure_segments(
    surface: &TorqueSurface,
    theta_rad: f64,
    torque_nm: f64,
    samples: usize,
) -> Result<PressureSegments, LimitError> {
    let pair_pa = surface.pressures_for_torque(theta_rad, torque_nm)?;
    // The same choice of agonist as `pressures_for_torque`: muscle 1 unless the torque is below
    // what both floors give (the floors exist: it found a pair).
    let floor = surface.floor_pressures_pa(theta_rad).unwrap_or(pair_pa);
    let [floor1, floor2] = surface.joint().muscle_torques_nm(theta_rad, floor);
    let antagonist = usize::from(torque_nm >= floor1 - floor2);
    let p_max = surface.joint().muscle().p_max_pa();
    let n = samples.max(2);
    let line = |theta: f64| -> Polyline {
        (0..n)
            .filter_map(|k| {
                let p = p_max * k as f64 / (n - 1) as f64;
                surface.phi_nm(theta, p).map(|t| [p, t])
            })
            .collect()
    };
    Ok(PressureSegments {
        theta_rad,
        torque_nm,
        muscle1: line(theta_rad),
        muscle2: line(-theta_rad),
        pair_pa,
        pair_nm: surface.joint().muscle_torques_nm(theta_rad, pair_pa),
        antagonist,
    })
}

/// Fig. 8: the working area in the torque-angle plane and the limit it gives for one torque.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkingAreaFigure {
    /// Sample angles, rad.
    pub theta_rad: Vec<f64>,
    /// Muscle 1's torque at its floor and at p_max, per angle (NaN where it cannot be taut).
    pub muscle1_nm: Vec<[f64; 2]>,
    /// Muscle 2's torque magnitude at its floor and at p_max, per angle.
    pub muscle2_nm: Vec<[f64; 2]>,
    /// Net torque span (τ_min, τ_max) per angle (NaN where empty).
    pub net_nm: Vec<[f64; 2]>,
    /// The required torque the limits are drawn for, N·m.
    pub torque_nm: f64,
    /// The reserve around it, N·m.
    pub reserve_nm: f64,
    /// The feasible interval for that torque, rad.
    pub limit_rad: Result<(f64, f64), LimitError>,
}

/// Samples Fig. 8 for joint `joint` (0-based) and a required torque.
pub fn working_area(
    limits: &LoadLimits,
    joint: usize,
    torque_nm: f64,
    samples: usize,
) -> WorkingAreaFigure {
    let surface = limits.surface(joint);
    let half = surface.half_range_rad();
    let n = samples.max(2);
    let p_max = surface.joint().muscle().p_max_pa();
    let mut fig = WorkingAreaFigure {
        theta_rad: Vec::with_capacity(n),
        muscle1_nm: Vec::with_capacity(n),
        muscle2_nm: Vec::with_capacity(n),
        net_nm: Vec::with_capacity(n),
        torque_nm,
        reserve_nm: limits.reserve_nm(),
        limit_rad: surface.feasible_interval_rad(torque_nm, limits.reserve_nm()),
    };
    for k in 0..n {
        let theta = -half + 2.0 * half * k as f64 / (n - 1) as f64;
        let hi = surface.joint().muscle_torques_nm(theta, [p_max; 2]);
        let (m1, m2, net) = match surface.floor_pressures_pa(theta) {
            Some(floor) => {
                let lo = surface.joint().muscle_torques_nm(theta, floor);
                let (a, b) = surface.torque_span_nm(theta);
                ([lo[0], hi[0]], [lo[1], hi[1]], [a, b])
            }
            None => ([f64::NAN; 2], [f64::NAN; 2], [f64::NAN; 2]),
        };
        fig.theta_rad.push(theta);
        fig.muscle1_nm.push(m1);
        fig.muscle2_nm.push(m2);
        fig.net_nm.push(net);
    }
    fig
}

/// One sample of Fig. 9.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionSample {
    /// Progress along the motion, 0..=1.
    pub progress: f64,
    /// Joint 1's angle, rad.
    pub q1_rad: f64,
    /// Joint 1's required torque, N·m.
    pub torque1_nm: f64,
    /// Joint 1's symmetric limit q_max,1(q), rad.
    pub qmax1_rad: f64,
}

/// Fig. 9 along a motion given as joint vectors (e.g. an IK path): joint 1's angle and limit.
pub fn joint1_along(
    limits: &LoadLimits,
    chain: &Chain,
    path: &[Vec<f64>],
) -> Result<Vec<MotionSample>, LimitError> {
    let n = path.len().max(2) - 1;
    path.iter()
        .enumerate()
        .map(|(k, q)| {
            let tau = limits.torques_nm(chain, q)?;
            Ok(MotionSample {
                progress: k as f64 / n as f64,
                q1_rad: q[0],
                torque1_nm: tau[0],
                qmax1_rad: limits.qmax_for_torque_rad(0, tau[0])?,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ArmConfig;

    #[test]
    fn fig7_marks_the_least_pressure_pair_on_both_segments() {
        let surface = super::super::tests::limits().surface(0);
        let theta = 20f64.to_radians();
        // Both agonists: muscle 2 against a negative torque, muscle 1 against a positive one.
        for torque in [-2.47, 1.0] {
            let fig = pressure_segments(surface, theta, torque, 121).unwrap();
            let [p1, p2] = fig.pair_pa;
            assert!(
                (fig.pair_nm[0] - fig.pair_nm[1] - torque).abs() < 1e-9,
                "{fig:?}"
            );
            assert_eq!(surface.phi_nm(theta, p1), Some(fig.pair_nm[0]));
            assert_eq!(surface.phi_nm(-theta, p2), Some(fig.pair_nm[1]));
            // The segments are the muscles' torques over pressure, rising, inside the working area.
            for line in [&fig.muscle1, &fig.muscle2] {
                assert!(line.len() > 10);
                assert!(
                    line.windows(2)
                        .all(|w| w[1][0] > w[0][0] && w[1][1] > w[0][1])
                );
            }
            // Every other pair that holds the torque needs more pressure in both muscles.
            let floor = surface.floor_pressures_pa(theta).unwrap();
            let antagonist = if torque > 0.0 { 1 } else { 0 };
            assert_eq!(fig.antagonist, antagonist);
            assert!((fig.pair_pa[antagonist] - floor[antagonist]).abs() < 1e-6);
            let mut others = 0;
            for k in 1..=10 {
                let at = floor[antagonist] + 0.3e5 * f64::from(k);
                let Some(other) = fig.pair_with_antagonist_at(surface, at) else {
                    continue;
                };
                others += 1;
                let held = surface.joint().torque_nm(theta, other);
                assert!((held - torque).abs() < 1e-9, "{other:?} holds {held}");
                assert!(
                    other[0] > p1 && other[1] > p2,
                    "{other:?} vs {:?}",
                    fig.pair_pa
                );
            }
            assert!(others >= 3, "{others} other pairs");
            assert_eq!(
                fig.pair_with_antagonist_at(surface, floor[antagonist] - 1e3),
                None
            );
        }
    }

    #[test]
    fn figure_data_is_consistent() {
        let cfg = ArmConfig::builtin().unwrap();
        let limits = super::super::tests::limits();
        let surface = limits.surface(0);
        let bars = surface_isobars(surface, &[1e5, 3e5, 6e5], 61);
        assert_eq!(bars.len(), 3);
        // Higher pressure, more torque, wherever both are defined at the same angle.
        let at_zero = |b: &Isobar| {
            b.pieces
                .iter()
                .flatten()
                .find(|p| p[0].abs() < 1e-9)
                .map(|p| p[1])
        };
        assert!(at_zero(&bars[2]).unwrap() > at_zero(&bars[1]).unwrap());
        // At 1 bar muscle 1 cannot reach the contracted end of the range: its isobar stops.
        let last = bars[0].pieces.last().unwrap().last().unwrap()[0];
        assert!(last < surface.half_range_rad() - 0.05, "{last}");

        let fig = working_area(limits, 0, 2.0, 101);
        let (lo, hi) = fig.limit_rad.unwrap();
        // Inside the interval the span covers τ ± reserve; at θ = hi + a bit it does not.
        for (t, net) in fig.theta_rad.iter().zip(&fig.net_nm) {
            let holds = net[0] <= 2.0 - fig.reserve_nm && 2.0 + fig.reserve_nm <= net[1];
            if *t > lo + 1e-3 && *t < hi - 1e-3 {
                assert!(holds, "θ {t}");
            }
            if *t > hi + 1e-3 || *t < lo - 1e-3 {
                assert!(!holds, "θ {t}");
            }
        }

        let chain = cfg.chain().unwrap();
        // A lean: q(s) = s·shape·20° for s in 0..=1.
        let shape = [1.0, 0.5, 0.5, 0.5, 0.5, 0.5];
        let path: Vec<Vec<f64>> = (0..21)
            .map(|k| {
                let s = k as f64 / 20.0;
                shape.iter().map(|w| s * w * 20f64.to_radians()).collect()
            })
            .collect();
        let samples = joint1_along(limits, &chain, &path).unwrap();
        assert_eq!(samples.len(), 21);
        assert!(samples.windows(2).all(|w| w[1].qmax1_rad < w[0].qmax1_rad));
        assert!(samples.iter().all(|s| s.q1_rad < s.qmax1_rad));
    }
}
