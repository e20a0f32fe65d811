//! The reachable workspace (docs/limits.md, "The reachable workspace"): the tool positions g(q) of
//! every pose q whose angles lie inside the limits at q itself, |q_i| ≤ q_max,i(q), as boundary
//! polygons in the base frame, m.
//!
//! [`compute`] finds the region (a flood fill over a grid, each node decided by a warm-started
//! projected least-squares solve, the boundary bisected on the grid lines); [`Region`] answers the
//! geometric questions the server and the console ask of it: inside or not, how far from the
//! boundary, and the closest point at least some distance inside it ([`Region::clamp`], the goal
//! a refused click or drag goes to instead).

mod compute;

pub use compute::{WorkspaceError, WorkspaceOptions, compute};

use crate::config::ArmConfig;
use crate::nominal::{ModelError, NominalModel};

/// The region of the arm of `cfg` carrying `payload_kg` at its tool, in its current limits (the
/// IK's: [`NominalModel`] as a [`crate::ik::limit_fn::LimitFn`]).
pub fn for_arm(
    cfg: &ArmConfig,
    payload_kg: f64,
    opts: &WorkspaceOptions,
) -> Result<Region, WorkspaceError> {
    let mut cfg = cfg.clone();
    cfg.masses.payload_kg = payload_kg;
    let model = NominalModel::from_config(&cfg).map_err(|e| match e {
        ModelError::Config(c) => c,
    })?;
    compute(model.chain(), &model, opts)
}

use serde::{Deserialize, Serialize};

/// How far inside the boundary clamped goals are put, m: a goal there solves with the IK (the
/// boundary is bisected to far less than this, and the accuracy tests move points this far).
pub const GOAL_INSET_M: f64 = 3e-3;

/// A planar region bounded by closed polygons, m.
///
/// Every ring keeps the region on its left: outer boundaries run counter-clockwise (positive
/// area), holes clockwise. Outer boundaries come first, largest first; holes after.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
pub struct Region {
    /// The rings, each a list of vertices `[x_m, y_m]` (the last joins the first).
    pub polygons: Vec<Vec<[f64; 2]>>,
    /// Area of the region (outer areas less holes), m².
    pub area_m2: f64,
}

/// Twice the signed area of a ring (positive: counter-clockwise).
fn twice_signed_area(ring: &[[f64; 2]]) -> f64 {
    let n = ring.len();
    (0..n)
        .map(|i| {
            let (a, b) = (ring[i], ring[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum()
}

/// Closest point to `p` on the segment `a`-`b` and its parameter in [0, 1].
fn closest_on_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> ([f64; 2], f64) {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ([a[0] + t * d[0], a[1] + t * d[1]], t)
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The unit normal pointing out of the region from edge `a`-`b` (the region lies on its left).
fn outward_normal(a: [f64; 2], b: [f64; 2]) -> Option<[f64; 2]> {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let len = dx.hypot(dy);
    (len > 0.0).then(|| [dy / len, -dx / len])
}

impl Region {
    /// A region from rings that keep it on their left; orders them (outer boundaries first,
    /// largest first, then holes) and sums the area.
    pub fn from_rings(mut rings: Vec<Vec<[f64; 2]>>) -> Self {
        rings.retain(|r| r.len() >= 3);
        let mut keyed: Vec<(f64, Vec<[f64; 2]>)> = rings
            .into_iter()
            .map(|r| (0.5 * twice_signed_area(&r), r))
            .collect();
        // Outer (positive) first by decreasing area, then holes by decreasing size.
        keyed.sort_by(|a, b| {
            let rank = |x: f64| if x > 0.0 { 0 } else { 1 };
            rank(a.0)
                .cmp(&rank(b.0))
                .then(b.0.abs().total_cmp(&a.0.abs()))
        });
        Self {
            area_m2: keyed.iter().map(|(a, _)| a).sum(),
            polygons: keyed.into_iter().map(|(_, r)| r).collect(),
        }
    }

    /// No ring at all: nothing is reachable.
    pub fn is_empty(&self) -> bool {
        self.polygons.is_empty()
    }

    fn edges(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        self.polygons.iter().flat_map(|ring| {
            let n = ring.len();
            (0..n).map(move |i| (ring[i], ring[(i + 1) % n]))
        })
    }

    /// Whether `p` lies inside (even-odd over every ring).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        let mut inside = false;
        for (a, b) in self.edges() {
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// Distance from `p` to the nearest boundary, m (∞ for an empty region).
    pub fn boundary_distance_m(&self, p: [f64; 2]) -> f64 {
        self.edges()
            .map(|(a, b)| dist(p, closest_on_segment(p, a, b).0))
            .fold(f64::INFINITY, f64::min)
    }

    /// Total length of the boundary, m.
    pub fn perimeter_m(&self) -> f64 {
        self.edges().map(|(a, b)| dist(a, b)).sum()
    }

    /// `count` points spread evenly along the whole boundary by arc length, each with the unit
    /// normal that points out of the region there.
    pub fn boundary_samples(&self, count: usize) -> Vec<([f64; 2], [f64; 2])> {
        let total = self.perimeter_m();
        if count == 0 || total <= 0.0 {
            return Vec::new();
        }
        let step = total / count as f64;
        let mut out = Vec::with_capacity(count);
        let mut next = 0.5 * step;
        let mut walked = 0.0;
        for (a, b) in self.edges() {
            let len = dist(a, b);
            let Some(nrm) = outward_normal(a, b) else {
                continue;
            };
            while next < walked + len && out.len() < count {
                let t = (next - walked) / len;
                out.push(([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])], nrm));
                next += step;
            }
            walked += len;
        }
        out
    }

    /// The point nearest `p` that lies inside with at least `inset_m` to the boundary: `p` itself
    /// when it already does; `None` when no part of the region is that wide.
    ///
    /// The inset boundary is made of the edges moved `inset_m` inwards, meeting at convex corners
    /// (and joined by arcs of that radius at concave ones, which at the vertex spacing of a
    /// computed region deviate from their chords by far less than a micrometre); the nearest
    /// point of each moved edge and each corner are the candidates, tried nearest first.
    pub fn clamp(&self, p: [f64; 2], inset_m: f64) -> Option<[f64; 2]> {
        if !(p[0].is_finite() && p[1].is_finite() && inset_m.is_finite() && inset_m >= 0.0) {
            return None;
        }
        let wide_enough = |c: [f64; 2]| {
            self.contains(c) && self.boundary_distance_m(c) >= inset_m * (1.0 - 1e-6) - 1e-12
        };
        if wide_enough(p) {
            return Some(p);
        }
        let mut candidates: Vec<(f64, [f64; 2])> = self
            .edges()
            .filter_map(|(a, b)| {
                let nrm = outward_normal(a, b)?;
                let a_in = [a[0] - inset_m * nrm[0], a[1] - inset_m * nrm[1]];
                let b_in = [b[0] - inset_m * nrm[0], b[1] - inset_m * nrm[1]];
                let c = closest_on_segment(p, a_in, b_in).0;
                Some((dist(p, c), c))
            })
            .collect();
        // Where two moved edges meet at a convex corner (the miter point).
        for ring in &self.polygons {
            let n = ring.len();
            for i in 0..n {
                let (a, v, b) = (ring[(i + n - 1) % n], ring[i], ring[(i + 1) % n]);
                let (Some(n1), Some(n2)) = (outward_normal(a, v), outward_normal(v, b)) else {
                    continue;
                };
                let k = 1.0 + n1[0] * n2[0] + n1[1] * n2[1];
                if k > 1e-9 {
                    let c = [
                        v[0] - inset_m * (n1[0] + n2[0]) / k,
                        v[1] - inset_m * (n1[1] + n2[1]) / k,
                    ];
                    candidates.push((dist(p, c), c));
                }
            }
        }
        candidates.sort_by(|a, b| a.0.total_cmp(&b.0));
        candidates
            .into_iter()
            .map(|(_, c)| c)
            .find(|c| wide_enough(*c))
    }
}

#[cfg(test)]
mod tests;
