//! Stribeck joint friction with stiction, as the simulator's implicit split step uses it: the
//! friction torque a joint moving at `v` feels, and the stick test (a joint at rest stays at rest
//! while the torque on it is below the static friction).

use crate::config::sim::FrictionParams;

/// Stribeck friction of one joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stribeck {
    params: FrictionParams,
}

impl Stribeck {
    /// Friction of `params`, scaled by `scale` (a drawn plant's friction scale).
    pub fn new(params: FrictionParams, scale: f64) -> Self {
        Self {
            params: FrictionParams {
                coulomb_nm: params.coulomb_nm * scale,
                static_nm: params.static_nm * scale,
                stribeck_rad_s: params.stribeck_rad_s,
            },
        }
    }

    /// Magnitude of the sliding friction at speed |v|, N·m (τ_S at rest, falling to τ_C).
    #[inline]
    pub fn magnitude_nm(&self, speed_rad_s: f64) -> f64 {
        let p = &self.params;
        let r = speed_rad_s / p.stribeck_rad_s;
        p.coulomb_nm + (p.static_nm - p.coulomb_nm) * (-r * r).exp()
    }

    /// The static (breakaway) torque, N·m.
    pub fn static_nm(&self) -> f64 {
        self.params.static_nm
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::sim::TruthConfig;

    #[test]
    fn stribeck_falls_from_static_to_coulomb() {
        let f = Stribeck::new(TruthConfig::default().friction, 1.0);
        let p = TruthConfig::default().friction;
        assert!((f.magnitude_nm(0.0) - p.static_nm).abs() < 1e-12);
        assert!((f.magnitude_nm(1.0) - p.coulomb_nm).abs() < 1e-6);
        assert!(f.magnitude_nm(0.005) < p.static_nm && f.magnitude_nm(0.005) > p.coulomb_nm);
    }
}
