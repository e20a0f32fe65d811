//! A muscle's pressure from the mass flow through its valve (ISO 6358) into a volume that changes
//! with contraction. The valve is a proportional pressure regulator: after its dead time it opens
//! towards the supply or the exhaust in proportion to the pressure error, fully beyond
//! `band_pa`. Flow through an opening of sonic conductance C and critical ratio b, upstream p_1
//! and downstream p_2 (absolute):
//! q_m = C·ρ_0·p_1·√(T_0/T) for p_2/p_1 ≤ b (choked), else
//! q_m = C·ρ_0·p_1·√(T_0/T)·√(1 − ((p_2/p_1 − b)/(1 − b))²).
//! Pressure: dp/dt = n/V·(R·T·q_m − p·dV/dt), V the muscle's volume plus the tube's.
//! Muscle volume of a cylindrical braid with fixed fibre length and braid angle α_0 at rest:
//! V(κ) = π r_0² l_0 (1 − κ)(1 − cos² α_0 (1 − κ)²) / sin² α_0.

use crate::config::sim::{FlowParams, FlowValveParams};

/// Atmospheric pressure, Pa (absolute).
pub const ATMOSPHERE_PA: f64 = 101_325.0;
/// Density of air at the ISO 8778 reference (20 °C, 100 kPa), kg/m³.
pub const RHO_0_KG_M3: f64 = 1.185;
/// Reference temperature of ISO 6358 conductances, K.
pub const T_0_K: f64 = 293.15;
/// Gas constant of air, J/(kg·K).
pub const R_AIR_J_KG_K: f64 = 287.05;
/// Explicit micro-steps per simulator sub-step: the regulator's proportional band closes with a
/// time constant below a millisecond on the fast valves.
pub const MICRO_STEPS: usize = 8;

/// ISO 6358 flow function: the fraction of the choked flow at pressure ratio `ratio` = p_2/p_1.
#[inline]
pub fn flow_fraction(ratio: f64, critical: f64) -> f64 {
    if ratio <= critical {
        1.0
    } else if ratio >= 1.0 {
        0.0
    } else {
        let x = (ratio - critical) / (1.0 - critical);
        (1.0 - x * x).max(0.0).sqrt()
    }
}

/// The muscle's geometry for its volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MuscleVolume {
    rest_m3: f64,
    cos2: f64,
    sin2: f64,
}

impl MuscleVolume {
    /// The volume law of a muscle of nominal length `nominal_length_m`.
    pub fn new(p: &FlowParams, nominal_length_m: f64) -> Self {
        let a = p.braid_angle_deg.to_radians();
        Self {
            rest_m3: std::f64::consts::PI * p.radius_m * p.radius_m * nominal_length_m,
            cos2: a.cos().powi(2),
            sin2: a.sin().powi(2),
        }
    }

    /// V(κ) and dV/dκ, m³.
    #[inline]
    pub fn volume_m3(&self, kappa: f64) -> (f64, f64) {
        let l = 1.0 - kappa;
        let v = self.rest_m3 * l * (1.0 - self.cos2 * l * l) / self.sin2;
        // d/dκ of l − cos² l³ is −1 + 3 cos² l².
        let dv = self.rest_m3 * (-1.0 + 3.0 * self.cos2 * l * l) / self.sin2;
        (v.max(1e-9), dv)
    }
}

/// One muscle's valve and pressure.
#[derive(Debug, Clone)]
pub struct FlowValve {
    history_pa: Vec<f64>,
    head: usize,
    delay_in: usize,
    delay_out: usize,
    valve: FlowValveParams,
    band_pa: f64,
    polytropic: f64,
    rt: f64,
    temp_factor: f64,
    pressure_pa: f64,
    fill_flow_kg_s: f64,
}

impl FlowValve {
    /// A valve stepped every `h_s` with dead times `delay_in_s`/`delay_out_s`, the muscle at
    /// `pressure_pa` (gauge).
    pub fn new(
        flow: &FlowParams,
        valve: FlowValveParams,
        delay_in_s: f64,
        delay_out_s: f64,
        h_s: f64,
        pressure_pa: f64,
    ) -> Self {
        let delay_in = (delay_in_s / h_s).round() as usize;
        let delay_out = (delay_out_s / h_s).round() as usize;
        Self {
            history_pa: vec![pressure_pa; delay_in.max(delay_out) + 1],
            head: 0,
            delay_in,
            delay_out,
            valve,
            band_pa: flow.band_pa,
            polytropic: flow.polytropic,
            rt: R_AIR_J_KG_K * flow.temperature_k,
            temp_factor: (T_0_K / flow.temperature_k).sqrt(),
            pressure_pa,
            fill_flow_kg_s: 0.0,
        }
    }

    /// Forgets the past: the muscle sits at `pressure_pa` and so did every set-point.
    pub fn reset(&mut self, pressure_pa: f64) {
        self.history_pa.fill(pressure_pa);
        self.pressure_pa = pressure_pa;
        self.fill_flow_kg_s = 0.0;
    }

    /// The muscle pressure now, Pa gauge.
    pub fn pressure_pa(&self) -> f64 {
        self.pressure_pa
    }

    /// Mass flow drawn from the supply in the last sub-step, kg/s.
    pub fn fill_flow_kg_s(&self) -> f64 {
        self.fill_flow_kg_s
    }

    fn past(&self, steps: usize) -> f64 {
        let len = self.history_pa.len();
        self.history_pa[(self.head + len - steps) % len]
    }

    /// One sub-step of `h_s` with the set-point `command_pa` issued now, the supply at
    /// `supply_pa` (gauge), the muscle's volume `volume_m3` changing at `dvolume_m3_s`.
    pub fn step(
        &mut self,
        h_s: f64,
        command_pa: f64,
        supply_pa: f64,
        volume_m3: f64,
        dvolume_m3_s: f64,
    ) {
        let len = self.history_pa.len();
        self.head = (self.head + 1) % len;
        self.history_pa[self.head] = command_pa.clamp(0.0, supply_pa.max(0.0));
        let fill = self.past(self.delay_in);
        let vent = self.past(self.delay_out);
        let v = volume_m3 + self.valve.tube_volume_m3;
        let dt = h_s / MICRO_STEPS as f64;
        let supply_abs = supply_pa.max(0.0) + ATMOSPHERE_PA;
        let mut filled_kg = 0.0;
        for _ in 0..MICRO_STEPS {
            let p_abs = self.pressure_pa + ATMOSPHERE_PA;
            // Filling follows the set-point of one inflate delay ago, venting the one of one
            // deflate delay ago; between the two the regulator is closed.
            let q_m = if fill > self.pressure_pa {
                let opening = ((fill - self.pressure_pa) / self.band_pa).min(1.0);
                let q = opening
                    * self.valve.fill_conductance_m3_s_pa
                    * RHO_0_KG_M3
                    * supply_abs
                    * self.temp_factor
                    * flow_fraction(p_abs / supply_abs, self.valve.critical_ratio);
                filled_kg += q * dt;
                q
            } else if vent < self.pressure_pa {
                let opening = ((self.pressure_pa - vent) / self.band_pa).min(1.0);
                -opening
                    * self.valve.vent_conductance_m3_s_pa
                    * RHO_0_KG_M3
                    * p_abs
                    * self.temp_factor
                    * flow_fraction(ATMOSPHERE_PA / p_abs, self.valve.critical_ratio)
            } else {
                0.0
            };
            let dp = self.polytropic / v * (self.rt * q_m - p_abs * dvolume_m3_s);
            self.pressure_pa = (self.pressure_pa + dt * dp).clamp(0.0, supply_pa.max(0.0));
        }
        self.fill_flow_kg_s = filled_kg / h_s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::sim::TruthConfig;

    #[test]
    fn flow_is_choked_below_the_critical_ratio_and_zero_without_a_drop() {
        assert_eq!(flow_fraction(0.2, 0.3), 1.0);
        assert_eq!(flow_fraction(1.0, 0.3), 0.0);
        let mid = flow_fraction(0.65, 0.3);
        assert!(mid > 0.0 && mid < 1.0);
        // Continuous at b.
        assert!((flow_fraction(0.3 + 1e-9, 0.3) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn the_volume_grows_as_the_muscle_contracts() {
        let p = TruthConfig::default().flow;
        let v = MuscleVolume::new(&p, 0.15);
        let (v0, dv0) = v.volume_m3(0.0);
        let (v1, _) = v.volume_m3(0.1);
        assert!((v0 - std::f64::consts::PI * 25e-6 * 0.15).abs() < 1e-12);
        assert!(v1 > v0 && dv0 > 0.0);
        // dV/dκ by finite differences.
        let (va, _) = v.volume_m3(0.05 - 1e-6);
        let (vb, _) = v.volume_m3(0.05 + 1e-6);
        let (_, dv) = v.volume_m3(0.05);
        assert!(((vb - va) / 2e-6 - dv).abs() < 1e-9 * dv.abs().max(1e-6));
    }

    /// A step fills after the dead time, flow-limited (slower for a larger step: the choked flow
    /// caps the rate), and a muscle that contracts with the valve closed loses pressure.
    #[test]
    fn a_step_shows_dead_time_and_flow_limited_filling() {
        let cfg = TruthConfig::default();
        let vol = MuscleVolume::new(&cfg.flow, 0.15);
        let (v, _) = vol.volume_m3(0.04);
        let h = 1e-3;
        let t63 = |step_pa: f64| {
            let mut valve = FlowValve::new(&cfg.flow, cfg.flow.fast, 0.015, 0.018, h, 1e5);
            for k in 1..2000 {
                valve.step(h, 1e5 + step_pa, 7e5, v, 0.0);
                if valve.pressure_pa() >= 1e5 + 0.632 * step_pa {
                    return k as f64 * h;
                }
            }
            f64::INFINITY
        };
        let small = t63(0.2e5);
        let large = t63(4e5);
        assert!(
            small > 0.015 && small < 0.03,
            "small step 63 % at {small} s"
        );
        assert!(large > small + 0.005, "large {large} s vs small {small} s");
        let mut valve = FlowValve::new(&cfg.flow, cfg.flow.fast, 0.015, 0.018, h, 3e5);
        let (_, dv) = vol.volume_m3(0.04);
        // Set-point equal to the pressure: the regulator is closed until the error appears.
        valve.step(h, 3e5, 7e5, v, dv * 0.5);
        assert!(
            valve.pressure_pa() < 3e5 - 1_000.0,
            "{}",
            valve.pressure_pa()
        );
    }
}
