//! The pneumatic muscle (docs/design.md §2.3): force F(P, κ) of a FESTO DMSP-10-150N from coefficients
//! kept in `assets/arm.toml`, its working area and a pressure-hysteresis model for the simulator.
//!
//! Contraction κ = (l_n − l)/l_n as a fraction (κ < 0 is stretch); pressure P in Pa, gauge.
//! - κ ≥ 0: the Sárosi form fitted to the DMSP-10-250 map, scaled to the short muscle,
//!   F = s_F·F_250(p, s_κ·κ) with F_250(p, κ) = (a·p + b)·e^{c·κ} + d·p·κ + e·p + f (p in bar,
//!   κ in %). For fixed κ this is affine in p, F = A(κ)·p + B(κ), which makes the inverse
//!   (pressure for a force) closed-form.
//! - κ < 0: the fit is not valid in stretch (it gives ≈ 1,100 N at 6 bar and −3 %). Instead
//!   F = max(F(p, 0), 0) + α(p)·s + β(p)·s² with s the stretch in %, α and β fitted per pressure row
//!   of a table (Festo's figures) and interpolated linearly in p.
//!
//! Everything is clamped at F ≥ 0: a muscle cannot push, it goes slack.

use crate::config::ConfigError;
use crate::config::muscle::{MuscleConfig, StretchRow};
use arrayvec::ArrayVec;

pub mod hysteresis;
#[cfg(test)]
mod tests;

/// Pa per bar.
const PA_PER_BAR: f64 = 1e5;
/// Most pressure rows a stretch table may have (keeps the inverse allocation-free).
pub const MAX_STRETCH_ROWS: usize = 16;

/// α(p)·s + β(p)·s² of one stretch row, p in bar.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StretchPoly {
    pressure_bar: f64,
    alpha: f64,
    beta: f64,
}

/// A pneumatic muscle: force map, working area and hysteresis width. Cheap to copy around;
/// every evaluation is a handful of flops and at most one `exp`.
#[derive(Debug, Clone, PartialEq)]
pub struct Muscle {
    nominal_length_m: f64,
    p_max_pa: f64,
    min_contraction: f64,
    kappa_max_at_p_max: f64,
    hysteresis_pa: f64,
    /// Fit coefficients with the two scales folded in (p in bar, κ in % of *this* muscle).
    a: f64,
    b: f64,
    c: f64,
    d: f64,
    e: f64,
    f: f64,
    stretch: Vec<StretchPoly>,
}

fn finite_positive(field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            field,
            v,
            "must be a finite number > 0",
        ))
    }
}

impl Muscle {
    /// Builds and checks the muscle of a `[muscle]` section.
    ///
    /// One piece: one check per field of the section, in its order, then the stretch fit; splitting
    /// would scatter the error messages away from the fields they name.
    pub fn from_config(cfg: &MuscleConfig) -> Result<Self, ConfigError> {
        finite_positive("muscle.nominal_length_m", cfg.nominal_length_m)?;
        finite_positive("muscle.p_max_pa", cfg.p_max_pa)?;
        if cfg.p_max_pa > 8.0 * PA_PER_BAR {
            return Err(ConfigError::invalid(
                "muscle.p_max_pa",
                cfg.p_max_pa,
                "the DMSP-10 is rated 0-8 bar: must be ≤ 800000",
            ));
        }
        finite_positive("muscle.force_scale", cfg.force_scale)?;
        finite_positive("muscle.contraction_scale", cfg.contraction_scale)?;
        if !(cfg.max_stretch_pct.is_finite() && (0.0..=10.0).contains(&cfg.max_stretch_pct)) {
            return Err(ConfigError::invalid(
                "muscle.max_stretch_pct",
                cfg.max_stretch_pct,
                "must be in [0, 10]",
            ));
        }
        if !(cfg.hysteresis_pa.is_finite() && cfg.hysteresis_pa >= 0.0) {
            return Err(ConfigError::invalid(
                "muscle.hysteresis_pa",
                cfg.hysteresis_pa,
                "must be ≥ 0",
            ));
        }
        let fit = cfg.fit;
        for (name, v) in [
            ("a", fit.a),
            ("b", fit.b),
            ("c", fit.c),
            ("d", fit.d),
            ("e", fit.e),
            ("f", fit.f),
        ] {
            if !v.is_finite() {
                return Err(ConfigError::invalid(
                    format!("muscle.fit.{name}"),
                    v,
                    "must be finite",
                ));
            }
        }
        // Fold the scales in: F = s_F·F_250(p, s_κ·κ%) is again of the fitted form in κ%.
        let (sf, sk) = (cfg.force_scale, cfg.contraction_scale);
        let mut muscle = Self {
            nominal_length_m: cfg.nominal_length_m,
            p_max_pa: cfg.p_max_pa,
            min_contraction: -cfg.max_stretch_pct / 100.0,
            kappa_max_at_p_max: 0.0,
            hysteresis_pa: cfg.hysteresis_pa,
            a: sf * fit.a,
            b: sf * fit.b,
            c: sk * fit.c,
            d: sf * sk * fit.d,
            e: sf * fit.e,
            f: sf * fit.f,
            stretch: Vec::new(),
        };
        muscle.stretch = muscle.fit_stretch_rows(&cfg.stretch)?;
        if muscle.force_n(cfg.p_max_pa, 0.0) <= 0.0 {
            return Err(ConfigError::invalid(
                "muscle.fit",
                format!("F(p_max, 0) = {:.1} N", muscle.force_n(cfg.p_max_pa, 0.0)),
                "the muscle gives no force at p_max: check the coefficients",
            ));
        }
        muscle.kappa_max_at_p_max = muscle.kappa_max(cfg.p_max_pa);
        // The inverse map needs F to grow with p everywhere in the working area.
        for i in 0..=20 {
            let kappa = muscle.min_contraction
                + (muscle.kappa_max_at_p_max - muscle.min_contraction) * i as f64 / 20.0;
            let lo = muscle.force_n(0.5 * cfg.p_max_pa, kappa);
            let hi = muscle.force_n(cfg.p_max_pa, kappa);
            if hi < lo {
                return Err(ConfigError::invalid(
                    "muscle",
                    format!("κ = {:.2} %", 100.0 * kappa),
                    "force falls with pressure there: the fit or the stretch table is not monotone",
                ));
            }
        }
        Ok(muscle)
    }

    /// Least-squares α·s + β·s² through each stretch row, on top of the κ = 0 force of its pressure.
    fn fit_stretch_rows(&self, rows: &[StretchRow]) -> Result<Vec<StretchPoly>, ConfigError> {
        if !(2..=MAX_STRETCH_ROWS).contains(&rows.len()) {
            return Err(ConfigError::invalid(
                "muscle.stretch",
                format!("{} rows", rows.len()),
                format!("give 2..={MAX_STRETCH_ROWS} pressure rows"),
            ));
        }
        let mut out: Vec<StretchPoly> = Vec::with_capacity(rows.len());
        for (i, row) in rows.iter().enumerate() {
            let field = format!("muscle.stretch[{}]", i + 1);
            let p_bar = row.pressure_pa / PA_PER_BAR;
            if !(row.pressure_pa.is_finite() && row.pressure_pa >= 0.0) {
                return Err(ConfigError::invalid(
                    format!("{field}.pressure_pa"),
                    row.pressure_pa,
                    "must be ≥ 0",
                ));
            }
            if let Some(prev) = out.last()
                && p_bar <= prev.pressure_bar
            {
                return Err(ConfigError::invalid(
                    format!("{field}.pressure_pa"),
                    row.pressure_pa,
                    "rows must have increasing pressures",
                ));
            }
            if row.stretch_pct.len() != row.force_n.len() || row.stretch_pct.len() < 2 {
                return Err(ConfigError::invalid(
                    format!("{field}.force_n"),
                    format!(
                        "{} forces for {} stretches",
                        row.force_n.len(),
                        row.stretch_pct.len()
                    ),
                    "give at least two (stretch, force) points",
                ));
            }
            let base = self.contracted_force_n(p_bar, 0.0).max(0.0);
            let (mut s11, mut s12, mut s22, mut r1, mut r2) = (0.0, 0.0, 0.0, 0.0, 0.0);
            for (&s, &f) in row.stretch_pct.iter().zip(&row.force_n) {
                if !(s.is_finite() && s > 0.0 && f.is_finite() && f >= 0.0) {
                    return Err(ConfigError::invalid(
                        field.clone(),
                        format!("({s} %, {f} N)"),
                        "stretch must be > 0 % and force ≥ 0 N",
                    ));
                }
                let y = f - base;
                s11 += s * s;
                s12 += s * s * s;
                s22 += s * s * s * s;
                r1 += s * y;
                r2 += s * s * y;
            }
            let det = s11 * s22 - s12 * s12;
            if det.abs() < 1e-12 * s11 * s22 {
                return Err(ConfigError::invalid(
                    format!("{field}.stretch_pct"),
                    format!("{:?}", row.stretch_pct),
                    "give at least two different stretches",
                ));
            }
            out.push(StretchPoly {
                pressure_bar: p_bar,
                alpha: (r1 * s22 - r2 * s12) / det,
                beta: (s11 * r2 - s12 * r1) / det,
            });
        }
        Ok(out)
    }

    /// (A, B) of the contracted region, F = A·p_bar + B (unclamped), at κ in %.
    #[inline]
    fn affine_in_p(&self, kappa_pct: f64) -> (f64, f64) {
        let ex = (self.c * kappa_pct).exp();
        (
            self.a * ex + self.d * kappa_pct + self.e,
            self.b * ex + self.f,
        )
    }

    /// The contracted-region fit, unclamped, p in bar, κ in %.
    #[inline]
    fn contracted_force_n(&self, p_bar: f64, kappa_pct: f64) -> f64 {
        let (a, b) = self.affine_in_p(kappa_pct);
        a * p_bar + b
    }

    /// α(p), β(p): linear in p between rows, extended linearly beyond the first and last row.
    #[inline]
    fn stretch_coefficients(&self, p_bar: f64) -> (f64, f64) {
        let rows = &self.stretch;
        let k = rows
            .iter()
            .skip(1)
            .position(|r| p_bar <= r.pressure_bar)
            .unwrap_or(rows.len() - 2);
        let (r0, r1) = (rows[k], rows[k + 1]);
        let t = (p_bar - r0.pressure_bar) / (r1.pressure_bar - r0.pressure_bar);
        (
            r0.alpha + t * (r1.alpha - r0.alpha),
            r0.beta + t * (r1.beta - r0.beta),
        )
    }

    /// Mean force F(P, κ), N (≥ 0). Defined for any input; only the working area is meaningful.
    #[inline]
    pub fn force_n(&self, pressure_pa: f64, kappa: f64) -> f64 {
        let p_bar = pressure_pa / PA_PER_BAR;
        if kappa >= 0.0 {
            self.contracted_force_n(p_bar, 100.0 * kappa).max(0.0)
        } else {
            let s = -100.0 * kappa;
            let (alpha, beta) = self.stretch_coefficients(p_bar);
            (self.contracted_force_n(p_bar, 0.0).max(0.0) + alpha * s + beta * s * s).max(0.0)
        }
    }

    /// The lowest gauge pressure at which the muscle pulls with `force_n` at contraction κ, Pa;
    /// `None` if no pressure does (the muscle is past κ_max(p) for all p, or too weak).
    /// Exact inverse of [`Muscle::force_n`] in p (it is piecewise affine in p); may exceed
    /// p_max: the caller checks the working area.
    pub fn pressure_for_force_pa(&self, force_n: f64, kappa: f64) -> Option<f64> {
        if force_n <= 0.0 {
            // Zero force needs no pressure (the muscle may go slack).
            return Some(0.0);
        }
        let target = force_n;
        let p_bar = if kappa >= 0.0 {
            let (a, b) = self.affine_in_p(100.0 * kappa);
            if a <= 0.0 {
                return None;
            }
            ((target - b) / a).max(0.0)
        } else {
            self.stretched_pressure_bar(target, kappa)?
        };
        Some(p_bar * PA_PER_BAR)
    }

    /// Inverse in the stretch region, where F is piecewise affine in p: pieces end at the stretch
    /// table's pressures and at the kink where the κ = 0 force turns positive.
    fn stretched_pressure_bar(&self, target: f64, kappa: f64) -> Option<f64> {
        let f_at = |p_bar: f64| self.force_n(p_bar * PA_PER_BAR, kappa);
        if f_at(0.0) >= target {
            return Some(0.0);
        }
        let (a0, b0) = self.affine_in_p(0.0);
        let kink = if a0 > 0.0 { -b0 / a0 } else { f64::INFINITY };
        let mut breaks: ArrayVec<f64, { MAX_STRETCH_ROWS + 2 }> = self
            .stretch
            .iter()
            .map(|r| r.pressure_bar)
            .chain([kink, f64::INFINITY])
            .filter(|p| *p > 0.0)
            .collect();
        breaks.sort_by(f64::total_cmp);
        let mut lo = 0.0;
        for hi in breaks {
            let probe = if hi.is_finite() { hi } else { lo + 1.0 };
            let (f_lo, f_hi) = (f_at(lo), f_at(probe));
            let slope = (f_hi - f_lo) / (probe - lo);
            if slope > 0.0 && (f_hi >= target || !hi.is_finite()) {
                return Some((lo + (target - f_lo) / slope).clamp(lo, hi));
            }
            lo = hi;
        }
        None
    }

    /// κ_max(P): the contraction at which the muscle at pressure P goes slack (F = 0). 0 if it is
    /// slack even at κ = 0 (very low pressure).
    pub fn kappa_max(&self, pressure_pa: f64) -> f64 {
        let p_bar = pressure_pa / PA_PER_BAR;
        if self.contracted_force_n(p_bar, 0.0) <= 0.0 {
            return 0.0;
        }
        // F falls monotonically with κ (c < 0, d·p < 0): bisect in κ%.
        let (mut lo, mut hi) = (0.0, 100.0);
        if self.contracted_force_n(p_bar, hi) > 0.0 {
            return 1.0;
        }
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if self.contracted_force_n(p_bar, mid) > 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        lo / 100.0
    }

    /// κ_max at p_max: no pressure can shorten the muscle further.
    pub fn kappa_max_at_p_max(&self) -> f64 {
        self.kappa_max_at_p_max
    }

    /// The stretch bound as a contraction (negative, e.g. −0.03).
    pub fn min_contraction(&self) -> f64 {
        self.min_contraction
    }

    /// Highest commanded pressure, Pa.
    pub fn p_max_pa(&self) -> f64 {
        self.p_max_pa
    }

    /// Nominal length l_n, m.
    pub fn nominal_length_m(&self) -> f64 {
        self.nominal_length_m
    }

    /// Half-width of the hysteresis band, Pa.
    pub fn hysteresis_pa(&self) -> f64 {
        self.hysteresis_pa
    }

    /// Whether (P, κ) lies in the working area: 0 ≤ P ≤ p_max, κ ≥ −max stretch, κ ≤ κ_max(P)
    /// (with F ≥ 0 this is the region where the muscle is taut).
    pub fn in_working_area(&self, pressure_pa: f64, kappa: f64) -> bool {
        (0.0..=self.p_max_pa).contains(&pressure_pa)
            && kappa >= self.min_contraction
            && (kappa < 0.0 || kappa <= self.kappa_max(pressure_pa))
    }
}
