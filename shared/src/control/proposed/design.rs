//! [`LoopDesign`]: the proposed controller's feedback at a working point, from its three
//! dimensionless gains and the nominal arm's mass matrix, stiffnesses and gravity coupling there.

use crate::JointVec;
use crate::config::gains::ProposedGains;
use crate::kinematics::JointMatrix;

/// Share of a joint's torque headroom (at the reference, towards the error) the P term may ask
/// for: the rest stays for the rate term to brake with, so a large step does not run into the
/// target at full torque behind the valves' delay.
const P_HEADROOM_SHARE: f64 = 0.5;
/// Damping ratio the predictor's joint model assumes for the bare joint (braid friction and
/// air flow; the nominal model has no damping term, a light one keeps the model's free
/// oscillation from outliving the real joint's).
pub(super) const MODEL_DAMPING: f64 = 0.2;

/// The arm's feedback design at a working point, from three dimensionless gains: every joint
/// gets the loop bandwidth ω = `bandwidth` / (dead time + lag) and damping ratio `damping`
/// through the nominal mass matrix, τ_fb = M (ω² e − 2ζω q̇) − G_c e + ∫ k_i e, so the joints do
/// not shake each other (a torque at joint 1 alone mostly swings the light links above it, whose
/// high-frequency inertia 1/(M⁻¹)₁₁ is far below M₁₁). G_c, the off-diagonal part of the gravity
/// Jacobian ∂τ_req/∂q, cancels the gravity coupling between joints that the per-joint
/// stiffnesses do not see. The muscles' own net stiffness K_i stays on top of the loop's: it is
/// the only stiffness not scaled by M, and in the directions where the links are light M ω² is
/// tiny while the muscles' damping is not, so without K those directions only creep back
/// (closed-loop poles at −0.2 and −2 s⁻¹ on the upright arm: the slow tails of joint 1). The
/// integral zero sits at `integral` × ω. The torque becomes an equilibrium shift v_i = τ_i / K_i
/// for the schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct LoopDesign {
    /// Loop bandwidth, rad/s.
    pub omega_rad_s: f64,
    /// Damping ratio.
    pub zeta: f64,
    /// Nominal mass matrix at the working point, kg·m².
    pub mass: JointMatrix,
    /// Its inverse (identity outside the n × n block), for the predictor.
    pub mass_inv: JointMatrix,
    /// Net stiffness of each joint at its working point, N·m/rad.
    pub stiffness_nm_per_rad: JointVec,
    /// Integral gains, N·m per rad·s.
    pub ki_nm_per_rad_s: JointVec,
    /// Per joint, the error range the P term acts on, `[−below, above]`, rad: beyond it the P
    /// demand would exceed [`P_HEADROOM_SHARE`] of the torque headroom.
    pub error_cap_rad: arrayvec::ArrayVec<[f64; 2], { crate::MAX_JOINTS }>,
    /// The gravity load's coupling between joints, ∂τ_req,i/∂q_j for i ≠ j (zero diagonal),
    /// N·m/rad: the per-joint stiffnesses do not see it (the links above a joint lean with it,
    /// which makes the upright arm's whole-arm sway soft). The P term cancels it and the
    /// predictor's model has it.
    pub gravity_coupling: JointMatrix,
    /// The reference the design is for (the coupling acts about it), rad.
    pub q_ref_rad: JointVec,
    /// A bound on the predictor model's fastest rate (Gershgorin on M⁻¹K and M⁻¹C), 1/s.
    pub model_rate_max_per_s: f64,
    /// The growth rate of the predictor model's fastest-growing mode without damping,
    /// √(−μ_min) for the smallest eigenvalue μ_min of M⁻¹(K + G_c) (0 when none is negative: the
    /// model is stable), 1/s. Where the links above a joint lean out under a heavy payload, the
    /// gravity coupling outweighs the muscles and the upright arm's model falls over on its own.
    pub model_growth_per_s: f64,
}

impl LoopDesign {
    /// The design for mass matrix `mass` (n × n block used), net stiffnesses `k`, torque
    /// headroom `[below, above]` (N·m, ≥ 0) and gravity Jacobian ∂τ_req/∂q (`None`: no
    /// coupling term) at the working point, behind valves of dead time plus lag `t_s`.
    pub fn new(
        gains: &ProposedGains,
        mass: JointMatrix,
        k: &[f64],
        headroom_nm: &[[f64; 2]],
        gravity_jacobian: Option<&JointMatrix>,
        t_s: f64,
    ) -> Self {
        let n = k.len();
        let omega = gains.bandwidth / t_s.max(1e-4);
        let mut padded = mass;
        for i in n..crate::MAX_JOINTS {
            padded[(i, i)] = 1.0;
        }
        let mass_inv = padded
            .try_inverse()
            .unwrap_or_else(|| JointMatrix::from_diagonal_element(0.0));
        let stiffness: JointVec = k.iter().map(|k| k.max(1e-6)).collect();
        let ki: JointVec = (0..n)
            .map(|i| {
                let inertial = mass[(i, i)] * omega * omega;
                gains.integral * omega * stiffness[i].max(inertial)
            })
            .collect();
        let mut gravity_coupling = JointMatrix::zeros();
        if let Some(jac) = gravity_jacobian {
            for i in 0..n {
                for j in 0..n {
                    if i != j {
                        gravity_coupling[(i, j)] = jac[(i, j)];
                    }
                }
            }
        }
        let (mut stiff, mut damp): (f64, f64) = (0.0, 0.0);
        for i in 0..n {
            let (mut ks, mut cs) = (0.0, 0.0);
            for j in 0..n {
                let c = 2.0 * MODEL_DAMPING * (stiffness[j] * mass[(j, j)]).sqrt();
                ks += (mass_inv[(i, j)] * stiffness[j]).abs();
                for l in 0..n {
                    ks += (mass_inv[(i, l)] * gravity_coupling[(l, j)]).abs();
                }
                cs += (mass_inv[(i, j)] * c).abs();
            }
            stiff = stiff.max(ks);
            damp = damp.max(cs);
        }
        let error_cap_rad = (0..n)
            .map(|i| {
                let p = (mass[(i, i)] * omega * omega).max(1e-9);
                let [below, above] = headroom_nm.get(i).copied().unwrap_or([0.0, 0.0]);
                [
                    P_HEADROOM_SHARE * below.max(0.0) / p,
                    P_HEADROOM_SHARE * above.max(0.0) / p,
                ]
            })
            .collect();
        let model_growth_per_s = growth_rate_per_s(&mass, &stiffness, &gravity_coupling, n);
        Self {
            model_growth_per_s,
            error_cap_rad,
            gravity_coupling,
            q_ref_rad: JointVec::new(),
            model_rate_max_per_s: stiff.sqrt().max(damp),
            omega_rad_s: omega,
            zeta: gains.damping,
            mass,
            mass_inv,
            stiffness_nm_per_rad: stiffness,
            ki_nm_per_rad_s: ki,
        }
    }
}

/// √(−μ_min) for the smallest eigenvalue μ_min of M⁻¹(K + G_c) on the n × n block, or 0 when it
/// is not negative. M is symmetric positive definite and K + G_c symmetric (G_c is part of the
/// Hessian of the potential energy), so with M = L Lᵀ the eigenvalues are those of the symmetric
/// L⁻¹ (K + G_c) L⁻ᵀ.
fn growth_rate_per_s(mass: &JointMatrix, k: &[f64], coupling: &JointMatrix, n: usize) -> f64 {
    let mut m = JointMatrix::identity();
    let mut s = JointMatrix::identity();
    for i in 0..n {
        for j in 0..n {
            m[(i, j)] = mass[(i, j)];
            s[(i, j)] = 0.5 * (coupling[(i, j)] + coupling[(j, i)]);
        }
        s[(i, i)] = k[i];
    }
    let Some(chol) = m.cholesky() else {
        return 0.0;
    };
    let Some(l_inv) = chol.l().try_inverse() else {
        return 0.0;
    };
    let sym = l_inv * s * l_inv.transpose();
    let sym = 0.5 * (sym + sym.transpose());
    let mu_min = sym.symmetric_eigenvalues().min();
    if mu_min < 0.0 { (-mu_min).sqrt() } else { 0.0 }
}
