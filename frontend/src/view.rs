//! Pure view geometry: where the arm goes on screen, how full a margin or pressure bar is, and
//! which colour warns. Screen coordinates are egui's logical pixels, y down; arm coordinates are
//! the base frame in metres, y up.

/// Margin below which a joint is shown in the danger colour (docs/design.md §2.5: red below 10 %).
pub const MARGIN_DANGER: f64 = 0.10;
/// Margin below which a joint is shown in the warning colour.
pub const MARGIN_WARN: f64 = 0.25;
/// Pressure a bar shows as full unless a larger one is seen (DMSP-10 default p_max, 6 bar).
pub const DEFAULT_BAR_FULL_PA: f64 = 600_000.0;

/// An axis-aligned box in the arm's base frame, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldBox {
    /// Lower-left corner (x, y), m.
    pub min_m: [f64; 2],
    /// Upper-right corner (x, y), m.
    pub max_m: [f64; 2],
}

/// The part of the plane worth showing for a chain of `reach_m` whose straight posture points
/// along `base_rad`: the half-disc on the base's side with a little floor below it for an upright
/// (or hanging) arm, the whole disc otherwise.
pub fn workspace_box(reach_m: f64, base_rad: f64) -> WorldBox {
    let r = if reach_m.is_finite() && reach_m > 0.0 {
        reach_m * 1.05
    } else {
        1.0
    };
    let floor = 0.12 * r;
    let s = base_rad.sin();
    if s > 0.9 {
        WorldBox {
            min_m: [-r, -floor],
            max_m: [r, r],
        }
    } else if s < -0.9 {
        WorldBox {
            min_m: [-r, -r],
            max_m: [r, floor],
        }
    } else {
        WorldBox {
            min_m: [-r, -r],
            max_m: [r, r],
        }
    }
}

/// The uniform-scale map between the arm's base frame (m, y up) and the screen (px, y down).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmTransform {
    /// Screen position of the base origin, px.
    pub origin_px: [f32; 2],
    /// Pixels per metre (same on both axes, so the arm is drawn to scale).
    pub px_per_m: f64,
}

impl ArmTransform {
    /// The largest transform that shows `world` centred inside the screen rectangle
    /// `rect_min_px`..`rect_min_px + rect_size_px`, keeping the aspect ratio.
    pub fn fit(world: WorldBox, rect_min_px: [f32; 2], rect_size_px: [f32; 2]) -> Self {
        let w_m = (world.max_m[0] - world.min_m[0]).max(1e-9);
        let h_m = (world.max_m[1] - world.min_m[1]).max(1e-9);
        let w_px = f64::from(rect_size_px[0].max(1.0));
        let h_px = f64::from(rect_size_px[1].max(1.0));
        let px_per_m = (w_px / w_m).min(h_px / h_m);
        // Centre the box: the unused slack is split evenly on the loose axis.
        let slack_x = w_px - w_m * px_per_m;
        let slack_y = h_px - h_m * px_per_m;
        let origin_x = f64::from(rect_min_px[0]) + slack_x / 2.0 - world.min_m[0] * px_per_m;
        let origin_y = f64::from(rect_min_px[1]) + slack_y / 2.0 + world.max_m[1] * px_per_m;
        Self {
            origin_px: [origin_x as f32, origin_y as f32],
            px_per_m,
        }
    }

    /// Arm point (m) → screen point (px).
    pub fn to_screen(&self, p_m: [f64; 2]) -> [f32; 2] {
        [
            (f64::from(self.origin_px[0]) + p_m[0] * self.px_per_m) as f32,
            (f64::from(self.origin_px[1]) - p_m[1] * self.px_per_m) as f32,
        ]
    }

    /// Screen point (px) → arm point (m); the inverse of [`Self::to_screen`].
    pub fn to_arm(&self, p_px: [f32; 2]) -> [f64; 2] {
        [
            (f64::from(p_px[0]) - f64::from(self.origin_px[0])) / self.px_per_m,
            (f64::from(self.origin_px[1]) - f64::from(p_px[1])) / self.px_per_m,
        ]
    }

    /// A length in metres as pixels.
    pub fn len_px(&self, len_m: f64) -> f32 {
        (len_m * self.px_per_m) as f32
    }
}

/// How much of the way to the limit in the direction of travel is left (docs/design.md §2.5):
/// `1 − q/hi` for `q ≥ 0`, `1 − q/lo` for `q < 0`; 1 = centred, 0 = at (or past) the limit.
/// A limit on the wrong side of zero leaves no margin on that side.
pub fn margin(q_rad: f64, limit_rad: [f64; 2]) -> f64 {
    let [lo, hi] = limit_rad;
    let m = if q_rad >= 0.0 {
        if hi > 0.0 { 1.0 - q_rad / hi } else { 0.0 }
    } else if lo < 0.0 {
        1.0 - q_rad / lo
    } else {
        0.0
    };
    if m.is_finite() {
        m.clamp(0.0, 1.0)
    } else {
        0.0
    }
}

/// How urgent a margin is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MarginLevel {
    /// Comfortably inside the limits.
    Ok,
    /// Getting close (below [`MARGIN_WARN`]).
    Warn,
    /// Below [`MARGIN_DANGER`]: the joint is almost at its limit.
    Danger,
}

impl MarginLevel {
    /// The level of a margin in 0..=1.
    pub fn of(margin: f64) -> Self {
        if margin < MARGIN_DANGER || margin.is_nan() {
            Self::Danger
        } else if margin < MARGIN_WARN {
            Self::Warn
        } else {
            Self::Ok
        }
    }

    /// Display colour, sRGB.
    pub fn rgb(self) -> [u8; 3] {
        match self {
            Self::Ok => [70, 170, 90],
            Self::Warn => [230, 170, 40],
            Self::Danger => [220, 50, 47],
        }
    }
}

/// Where a value sits on a bar from 0 to `full`, clamped to 0..=1 (gauge pressures below
/// atmosphere and overshoots pin at the ends instead of drawing outside the bar).
pub fn bar_fraction(value: f64, full: f64) -> f32 {
    if full.is_nan() || full <= 0.0 || !value.is_finite() {
        return 0.0;
    }
    (value / full).clamp(0.0, 1.0) as f32
}

/// The pressure a bar shows as full: [`DEFAULT_BAR_FULL_PA`], or a round 100 kPa step above the
/// largest pressure seen so that no bar is pinned at its end for long.
pub fn bar_full_pa(largest_seen_pa: f64) -> f64 {
    if largest_seen_pa.is_finite() && largest_seen_pa > DEFAULT_BAR_FULL_PA {
        (largest_seen_pa / 100_000.0).ceil() * 100_000.0
    } else {
        DEFAULT_BAR_FULL_PA
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn upright_arm_fills_the_width_with_the_base_near_the_bottom() {
        let world = workspace_box(0.6, std::f64::consts::FRAC_PI_2);
        let t = ArmTransform::fit(world, [0.0, 0.0], [800.0, 600.0]);
        // Width 1.26 m, height 0.7056 m: the width binds at 800 px.
        assert!((t.px_per_m - 800.0 / 1.26).abs() < 1e-6, "{t:?}");
        let base = t.to_screen([0.0, 0.0]);
        assert!((base[0] - 400.0).abs() < 1e-3);
        assert!(base[1] > 450.0 && base[1] < 600.0, "base at {base:?}");
        // The straight arm's tip is above the base and on screen.
        let tip = t.to_screen([0.0, 0.6]);
        assert!(tip[1] < base[1] && tip[1] > 0.0, "tip at {tip:?}");
        // The scale is uniform: 0.1 m is the same length in x and y.
        let dx = t.to_screen([0.1, 0.0])[0] - base[0];
        let dy = base[1] - t.to_screen([0.0, 0.1])[1];
        assert!((dx - dy).abs() < 1e-3);
    }

    #[test]
    fn a_sideways_arm_shows_the_whole_disc() {
        let w = workspace_box(1.0, 0.0);
        assert_eq!(w.min_m, [-1.05, -1.05]);
        assert_eq!(w.max_m, [1.05, 1.05]);
        let hanging = workspace_box(1.0, -std::f64::consts::FRAC_PI_2);
        assert!(hanging.max_m[1] < 0.2 && hanging.min_m[1] < -1.0);
        // Nonsense reach still gives a usable box.
        assert!(workspace_box(f64::NAN, 0.0).max_m[0] > 0.0);
    }

    proptest! {
        #[test]
        fn screen_and_arm_coordinates_round_trip(
            x in -1.0f64..1.0, y in -1.0f64..1.0,
            w in 50.0f32..2000.0, h in 50.0f32..2000.0,
            left in 0.0f32..500.0, top in 0.0f32..500.0,
        ) {
            let t = ArmTransform::fit(workspace_box(0.6, std::f64::consts::FRAC_PI_2), [left, top], [w, h]);
            let back = t.to_arm(t.to_screen([x, y]));
            // f32 screen coordinates: sub-pixel error, i.e. well under a millimetre here.
            prop_assert!((back[0] - x).abs() < 1e-3 && (back[1] - y).abs() < 1e-3);
        }

        #[test]
        fn the_fitted_box_stays_inside_the_rect(
            w in 50.0f32..2000.0, h in 50.0f32..2000.0, base in -3.2f64..3.2,
        ) {
            let world = workspace_box(0.6, base);
            let t = ArmTransform::fit(world, [10.0, 20.0], [w, h]);
            for p in [world.min_m, world.max_m, [world.min_m[0], world.max_m[1]]] {
                let s = t.to_screen(p);
                prop_assert!(s[0] >= 10.0 - 0.01 && s[0] <= 10.0 + w + 0.01);
                prop_assert!(s[1] >= 20.0 - 0.01 && s[1] <= 20.0 + h + 0.01);
            }
        }
    }

    #[test]
    fn margin_follows_the_direction_of_travel() {
        let lim = [-0.4, 0.5];
        assert_eq!(margin(0.0, lim), 1.0);
        assert!((margin(0.25, lim) - 0.5).abs() < 1e-12);
        assert!((margin(-0.3, lim) - 0.25).abs() < 1e-12);
        assert_eq!(margin(0.5, lim), 0.0);
        assert_eq!(margin(0.7, lim), 0.0, "past the limit pins at 0");
        assert_eq!(
            margin(-0.1, [0.1, 0.5]),
            0.0,
            "no room below a positive lower limit"
        );
        assert_eq!(margin(f64::NAN, lim), 0.0);
    }

    #[test]
    fn margin_colours_turn_red_below_ten_percent() {
        assert_eq!(
            MarginLevel::of(margin(0.46, [-0.5, 0.5])),
            MarginLevel::Danger
        );
        assert_eq!(MarginLevel::of(0.0999), MarginLevel::Danger);
        assert_eq!(MarginLevel::of(0.10), MarginLevel::Warn);
        assert_eq!(MarginLevel::of(0.2), MarginLevel::Warn);
        assert_eq!(MarginLevel::of(0.9), MarginLevel::Ok);
        assert_eq!(MarginLevel::of(f64::NAN), MarginLevel::Danger);
        assert_ne!(MarginLevel::Danger.rgb(), MarginLevel::Ok.rgb());
        let red = MarginLevel::Danger.rgb();
        assert!(red[0] > 2 * red[1].max(red[2]), "danger is red: {red:?}");
    }

    #[test]
    fn pressure_bars_scale_and_clamp() {
        assert_eq!(bar_fraction(300_000.0, 600_000.0), 0.5);
        assert_eq!(bar_fraction(-5_000.0, 600_000.0), 0.0);
        assert_eq!(bar_fraction(900_000.0, 600_000.0), 1.0);
        assert_eq!(bar_fraction(f64::NAN, 600_000.0), 0.0);
        assert_eq!(bar_fraction(1.0, 0.0), 0.0);
        assert_eq!(bar_full_pa(250_000.0), DEFAULT_BAR_FULL_PA);
        assert_eq!(bar_full_pa(720_000.0), 800_000.0);
        assert_eq!(bar_full_pa(f64::INFINITY), DEFAULT_BAR_FULL_PA);
    }
}
