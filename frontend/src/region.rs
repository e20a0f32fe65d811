//! The reachable region as the console shades it: the server's boundary rings
//! (`GET /api/workspace`) cut into horizontal spans of screen rows, so any region (several
//! pieces, holes) fills with plain rectangles and the even-odd rule.

use crate::view::ArmTransform;

/// One row of the shading: the pixel rows `y_px .. y_px + h_px` are inside the region over
/// each span `[x0_px, x1_px]`.
#[derive(Debug, Clone, PartialEq)]
pub struct ShadeRow {
    /// Top of the row, px.
    pub y_px: f32,
    /// Height of the row, px.
    pub h_px: f32,
    /// Inside spans, left to right, px.
    pub spans_px: Vec<[f32; 2]>,
}

/// Where the horizontal line at height `y_m` is inside `rings` (even-odd), as `[x0_m, x1_m]`
/// intervals from left to right.
pub fn spans_at(rings: &[Vec<[f64; 2]>], y_m: f64) -> Vec<[f64; 2]> {
    let mut xs: Vec<f64> = Vec::new();
    for ring in rings {
        let n = ring.len();
        for i in 0..n {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            // Half-open in y, so a vertex on the line is counted once.
            if (a[1] > y_m) != (b[1] > y_m) {
                xs.push(a[0] + (y_m - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
            }
        }
    }
    xs.retain(|x| x.is_finite());
    xs.sort_by(f64::total_cmp);
    xs.chunks_exact(2).map(|c| [c[0], c[1]]).collect()
}

/// The shading of `rings` under `t`, in rows `row_px` high, each sampled at its middle.
pub fn shade(rings: &[Vec<[f64; 2]>], t: &ArmTransform, row_px: f32) -> Vec<ShadeRow> {
    let ys = rings.iter().flatten().map(|p| p[1]);
    let (lo_m, hi_m) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), y| {
        (lo.min(y), hi.max(y))
    });
    if !(lo_m.is_finite() && hi_m.is_finite() && row_px > 0.0) {
        return Vec::new();
    }
    let (top_px, bottom_px) = (t.to_screen([0.0, hi_m])[1], t.to_screen([0.0, lo_m])[1]);
    let rows = ((bottom_px - top_px) / row_px).ceil().max(0.0) as usize;
    (0..rows)
        .filter_map(|k| {
            let y_px = top_px + k as f32 * row_px;
            let y_m = t.to_arm([0.0, y_px + 0.5 * row_px])[1];
            let spans_px: Vec<[f32; 2]> = spans_at(rings, y_m)
                .into_iter()
                .map(|[a, b]| [t.to_screen([a, 0.0])[0], t.to_screen([b, 0.0])[0]])
                .collect();
            (!spans_px.is_empty()).then_some(ShadeRow {
                y_px,
                h_px: row_px,
                spans_px,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use pneumarm::workspace::Region;

    /// A square ring, counter-clockwise (or clockwise: a hole), of half-width `r` round `c`.
    fn square(c: [f64; 2], r: f64, hole: bool) -> Vec<[f64; 2]> {
        let mut ring = vec![
            [c[0] - r, c[1] - r],
            [c[0] + r, c[1] - r],
            [c[0] + r, c[1] + r],
            [c[0] - r, c[1] + r],
        ];
        if hole {
            ring.reverse();
        }
        ring
    }

    #[test]
    fn a_region_with_a_hole_and_a_second_piece_is_cut_into_its_spans() {
        let rings = vec![
            square([0.0, 0.5], 0.2, false),
            square([0.0, 0.5], 0.05, true),
            square([0.5, 0.5], 0.05, false),
        ];
        let spans = spans_at(&rings, 0.5);
        let want = [[-0.2, -0.05], [0.05, 0.2], [0.45, 0.55]];
        assert_eq!(spans.len(), want.len(), "{spans:?}");
        for (s, w) in spans.iter().zip(&want) {
            assert!(
                (s[0] - w[0]).abs() < 1e-12 && (s[1] - w[1]).abs() < 1e-12,
                "{spans:?}"
            );
        }
        assert_eq!(spans_at(&rings, 0.9), Vec::<[f64; 2]>::new());
    }

    #[test]
    fn the_shaded_pixels_are_the_region_s_points() {
        let rings = vec![
            square([0.1, 0.4], 0.15, false),
            square([0.1, 0.4], 0.05, true),
        ];
        let region = Region::from_rings(rings.clone());
        let t = ArmTransform {
            origin_px: [400.0, 600.0],
            px_per_m: 1000.0,
        };
        let rows = shade(&rings, &t, 2.0);
        assert_eq!(rows.len(), 150, "0.3 m at 2 px a row");
        // The middle of every shaded pixel row is inside, and a point just beyond a span is not.
        for row in &rows {
            for s in &row.spans_px {
                let y = row.y_px + 0.5 * row.h_px;
                assert!(region.contains(t.to_arm([0.5 * (s[0] + s[1]), y])));
                assert!(!region.contains(t.to_arm([s[1] + 1.0, y])));
            }
        }
        assert!(shade(&[], &t, 2.0).is_empty());
        assert!(shade(&rings, &t, 0.0).is_empty());
    }
}
