//! Computing the reachable region: a flood fill over a square grid from poses known to be
//! feasible, every node decided by a projected least-squares solve warm-started at a neighbour's
//! pose, then marching squares with each boundary crossing bisected on its grid line.
//!
//! Why this finds the region: a grid node is marked inside only with a pose that reaches it
//! exactly (|g(q) − x| ≤ [`REACHED_M`]) and lies inside its own limits (the projection keeps every
//! iterate there), so no point outside the region is ever marked inside. Points inside are found
//! from a neighbour 1 cell away whose pose nearly reaches them already, where the solve is a few
//! Gauss-Newton steps; a node the first neighbour fails on is tried again from the others. The
//! tests check both directions (docs/limits.md).
//!
//! Where the boundary lies is set by the bisection, not by the grid: each crossing is placed to
//! within [`WorkspaceOptions::tolerance_m`] on its grid line, and between two crossings one cell
//! apart the boundary is a chord, off a smooth boundary of radius R by cell²/(8R) (0.16 mm for
//! the default arm's 8 mm cells where R = 50 mm), and a corner of it is cut by at most a cell's
//! diagonal, over the few samples next to it. The grid only has to see which cells the boundary
//! crosses, so its cell is the smallest part of the region (or gap in it) that is sure to be
//! found, and the cost of the fill grows with the area over the cell squared: the cell is as
//! coarse as the accuracy tests allow.

use std::collections::{HashMap, VecDeque};

use nalgebra::Point2;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::Region;
use crate::MAX_JOINTS;
use crate::ik::limit_fn::{LimitFn, project_inside};
use crate::ik::reach::reach;
use crate::kinematics::Chain;

/// How the region is computed.
#[derive(Debug, Clone, PartialEq)]
pub struct WorkspaceOptions {
    /// Grid cells across the disc of the arm's reach (its diameter); the cell is the smallest
    /// feature the flood is sure to see (8 mm for the default arm at 150).
    pub cells_across: usize,
    /// The boundary is bisected on each grid line until its bracket is shorter than this, m.
    pub tolerance_m: f64,
    /// Random feasible poses the flood starts from besides the straight arm (for regions in
    /// several pieces).
    pub seeds: usize,
    /// Least-squares steps allowed from a neighbour's pose.
    pub step_iterations: usize,
    /// Times a node is tried (from different neighbours) before it is taken as outside.
    pub tries: u8,
    /// Share of each limit the poses keep clear of (0: up to the limits themselves).
    pub margin: f64,
}

impl Default for WorkspaceOptions {
    fn default() -> Self {
        Self {
            cells_across: 150,
            tolerance_m: 2.5e-4,
            seeds: 64,
            step_iterations: 40,
            tries: 3,
            margin: 0.0,
        }
    }
}

/// Why no region was computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WorkspaceError {
    /// Bad options.
    #[error("invalid workspace options: {0}")]
    Options(String),
    /// No pose of the arm lies inside its own limits (the muscles cannot hold any).
    #[error("no pose of the arm lies inside its own limits")]
    NoFeasiblePose,
    /// The arm's config is unusable (for [`super::for_arm`]).
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

type Pose = [f64; MAX_JOINTS];

fn pose(q: crate::JointVec) -> Pose {
    let mut p = [0.0; MAX_JOINTS];
    p[..q.len()].copy_from_slice(&q);
    p
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Node {
    Unknown,
    /// Reached, with the index of its pose.
    Inside(u32),
    /// Not reached after this many tries.
    Outside(u8),
}

struct Grid<'a> {
    chain: &'a Chain,
    limit_fn: &'a dyn LimitFn,
    opts: &'a WorkspaceOptions,
    /// Nodes per side.
    side: usize,
    /// Cell size, m.
    cell_m: f64,
    /// Coordinate of node 0 on both axes, m.
    origin_m: f64,
    nodes: Vec<Node>,
    poses: Vec<Pose>,
}

impl Grid<'_> {
    fn point(&self, idx: usize) -> [f64; 2] {
        let (i, j) = (idx % self.side, idx / self.side);
        [
            self.origin_m + i as f64 * self.cell_m,
            self.origin_m + j as f64 * self.cell_m,
        ]
    }

    fn nearest(&self, p: Point2<f64>) -> Option<usize> {
        let i = ((p.x - self.origin_m) / self.cell_m).round();
        let j = ((p.y - self.origin_m) / self.cell_m).round();
        let side = self.side as f64;
        ((0.0..side).contains(&i) && (0.0..side).contains(&j))
            .then(|| j as usize * self.side + i as usize)
    }

    /// A pose inside its own limits that puts the tool on `x`, from `from`.
    fn reach(&self, from: &Pose, x: [f64; 2], iterations: usize) -> Option<Pose> {
        if x[0].hypot(x[1]) > self.chain.reach_m() {
            return None;
        }
        reach(
            self.chain,
            self.limit_fn,
            &from[..self.chain.n()],
            Point2::from(x),
            iterations,
            self.opts.margin,
        )
        .map(pose)
    }

    /// A pose for `x` found afresh: the barrier optimum inside the limits of the straight arm,
    /// moved inside its own limits, then [`reach`]ed from there.
    fn fresh(&self, x: [f64; 2]) -> Option<Pose> {
        let n = self.chain.n();
        let zeros = [0.0; MAX_JOINTS];
        let qmax0 = self.limit_fn.qmax_rad(&zeros[..n])?;
        let opts = crate::ik::Options {
            max_iterations: 30,
            ..crate::ik::Options::default()
        };
        let sol = crate::ik::solve(self.chain, &qmax0, x, &zeros[..n], &opts).ok()?;
        let mut q = pose(sol.q_rad);
        if !project_inside(self.limit_fn, &mut q[..n], self.opts.margin) {
            return None;
        }
        self.reach(&q, x, self.opts.step_iterations)
    }

    fn mark_inside(&mut self, idx: usize, pose: Pose, queue: &mut VecDeque<usize>) {
        let k = u32::try_from(self.poses.len()).unwrap_or(u32::MAX);
        self.poses.push(pose);
        self.nodes[idx] = Node::Inside(k);
        queue.push_back(idx);
    }

    fn pose_of(&self, idx: usize) -> Option<&Pose> {
        match self.nodes[idx] {
            Node::Inside(k) => self.poses.get(k as usize),
            _ => None,
        }
    }

    fn flood(&mut self, seeds: &[Pose]) {
        let mut queue = VecDeque::new();
        for s in seeds {
            let n = self.chain.n();
            let Some(idx) = self.nearest(self.chain.forward(&s[..n])) else {
                continue;
            };
            if matches!(self.nodes[idx], Node::Inside(_)) {
                continue;
            }
            if let Some(q) = self.reach(s, self.point(idx), self.opts.step_iterations) {
                self.mark_inside(idx, q, &mut queue);
            }
        }
        while let Some(idx) = queue.pop_front() {
            let Some(&pose) = self.pose_of(idx) else {
                continue;
            };
            let (i, j) = (idx % self.side, idx / self.side);
            let neighbours = [
                (i > 0).then(|| idx - 1),
                (i + 1 < self.side).then(|| idx + 1),
                (j > 0).then(|| idx - self.side),
                (j + 1 < self.side).then(|| idx + self.side),
            ];
            for nb in neighbours.into_iter().flatten() {
                let tries = match self.nodes[nb] {
                    Node::Unknown => 0,
                    Node::Outside(t) if t < self.opts.tries => t,
                    _ => continue,
                };
                let x = self.point(nb);
                let found = self
                    .reach(&pose, x, self.opts.step_iterations)
                    // Once per node: from the fixed-limit barrier optimum, a pose of another
                    // branch than the neighbour's (the bend spread over every joint).
                    .or_else(|| (tries == 0).then(|| self.fresh(x)).flatten());
                match found {
                    Some(q) => self.mark_inside(nb, q, &mut queue),
                    None => self.nodes[nb] = Node::Outside(tries + 1),
                }
            }
        }
    }

    /// The boundary on the grid line from inside node `a` to outside node `b`, bisected.
    fn crossing(&self, a: usize, b: usize) -> [f64; 2] {
        let (pa, pb) = (self.point(a), self.point(b));
        let at = |t: f64| [pa[0] + t * (pb[0] - pa[0]), pa[1] + t * (pb[1] - pa[1])];
        let Some(&start) = self.pose_of(a) else {
            return at(0.5);
        };
        let (mut lo, mut hi, mut pose) = (0.0, 1.0, start);
        while (hi - lo) * self.cell_m > self.opts.tolerance_m {
            let mid = 0.5 * (lo + hi);
            match self.reach(&pose, at(mid), self.opts.step_iterations) {
                Some(q) => {
                    lo = mid;
                    pose = q;
                }
                None => hi = mid,
            }
        }
        at(0.5 * (lo + hi))
    }

    fn inside(&self, idx: usize) -> bool {
        matches!(self.nodes[idx], Node::Inside(_))
    }

    /// Marching squares: per cell, boundary segments from the edge where a counter-clockwise walk
    /// round the cell leaves the region to the edge where it re-enters, so the region stays on the
    /// left; linked into rings through the edges they share.
    fn rings(&self) -> Vec<Vec<[f64; 2]>> {
        let side = self.side;
        // Edge ids: 2·node for the edge to the right of a node, 2·node + 1 for the one above it.
        let mut next_of: HashMap<usize, usize> = HashMap::new();
        let mut where_m: HashMap<usize, [f64; 2]> = HashMap::new();
        for j in 0..side - 1 {
            for i in 0..side - 1 {
                let c = [
                    j * side + i,
                    j * side + i + 1,
                    (j + 1) * side + i + 1,
                    (j + 1) * side + i,
                ];
                let inside = c.map(|k| self.inside(k));
                if inside.iter().all(|v| *v) || inside.iter().all(|v| !*v) {
                    continue;
                }
                let edge = [2 * c[0], 2 * c[1] + 1, 2 * c[3], 2 * c[0] + 1];
                let crossing = |k: usize| inside[k] != inside[(k + 1) % 4];
                let saddle = (0..4).all(crossing);
                let centre_inside = saddle && self.centre_reached(&c, &inside);
                for k in (0..4).filter(|&k| inside[k] && !inside[(k + 1) % 4]) {
                    let end = if !saddle {
                        (1..4)
                            .map(|s| (k + s) % 4)
                            .find(|&e| !inside[e] && inside[(e + 1) % 4])
                    } else if centre_inside {
                        Some((k + 1) % 4)
                    } else {
                        Some((k + 3) % 4)
                    };
                    let Some(e) = end else { continue };
                    next_of.insert(edge[k], edge[e]);
                    for (kk, id) in [(k, edge[k]), (e, edge[e])] {
                        where_m.entry(id).or_insert_with(|| {
                            let (a, b) = (c[kk], c[(kk + 1) % 4]);
                            if inside[kk] {
                                self.crossing(a, b)
                            } else {
                                self.crossing(b, a)
                            }
                        });
                    }
                }
            }
        }
        let mut starts: Vec<usize> = next_of.keys().copied().collect();
        starts.sort_unstable();
        let mut done = std::collections::HashSet::new();
        let mut rings = Vec::new();
        for s in starts {
            if done.contains(&s) {
                continue;
            }
            let mut ring = Vec::new();
            let mut cur = s;
            let closed = loop {
                if !done.insert(cur) {
                    break cur == s;
                }
                let (Some(p), Some(&nx)) = (where_m.get(&cur), next_of.get(&cur)) else {
                    break false;
                };
                ring.push(*p);
                cur = nx;
            };
            if closed {
                rings.push(ring);
            }
        }
        rings
    }

    /// Whether the centre of a saddle cell is reached from one of its inside corners.
    fn centre_reached(&self, corners: &[usize; 4], inside: &[bool; 4]) -> bool {
        let (p0, p2) = (self.point(corners[0]), self.point(corners[2]));
        let centre = [0.5 * (p0[0] + p2[0]), 0.5 * (p0[1] + p2[1])];
        corners
            .iter()
            .zip(inside)
            .filter(|(_, i)| **i)
            .filter_map(|(k, _)| self.pose_of(*k))
            .any(|pose| {
                self.reach(pose, centre, self.opts.step_iterations)
                    .is_some()
            })
    }
}

/// The region the tool reaches with every joint inside the limits `limit_fn` gives at the pose
/// itself. Deterministic (the random seed poses come from a fixed seed).
pub fn compute(
    chain: &Chain,
    limit_fn: &dyn LimitFn,
    opts: &WorkspaceOptions,
) -> Result<Region, WorkspaceError> {
    if opts.cells_across < 8 || opts.cells_across > 4000 {
        return Err(WorkspaceError::Options(format!(
            "cells_across = {} must be in 8..=4000",
            opts.cells_across
        )));
    }
    if !(opts.tolerance_m.is_finite() && opts.tolerance_m > 0.0) {
        return Err(WorkspaceError::Options(format!(
            "tolerance_m = {} must be > 0",
            opts.tolerance_m
        )));
    }
    let reach = chain.reach_m();
    let cell_m = 2.0 * reach / opts.cells_across as f64;
    // One cell of margin round the disc: the outermost nodes are always outside.
    let side = opts.cells_across + 3;
    let mut grid = Grid {
        chain,
        limit_fn,
        opts,
        side,
        cell_m,
        origin_m: -reach - cell_m,
        nodes: vec![Node::Unknown; side * side],
        poses: Vec::new(),
    };
    let seeds = seed_poses(chain, limit_fn, opts.seeds, opts.margin);
    if seeds.is_empty() {
        return Err(WorkspaceError::NoFeasiblePose);
    }
    grid.flood(&seeds);
    Ok(Region::from_rings(grid.rings()))
}

/// The straight arm and `count` random poses, each moved inside its own limits; those that
/// cannot be are left out.
fn seed_poses(chain: &Chain, limit_fn: &dyn LimitFn, count: usize, margin: f64) -> Vec<Pose> {
    let n = chain.n();
    let zeros = [0.0; MAX_JOINTS];
    let Some(spread) = limit_fn.qmax_rad(&zeros[..n]) else {
        return Vec::new();
    };
    let mut rng = StdRng::seed_from_u64(0x5eed_fa11);
    let mut out = Vec::with_capacity(count + 1);
    for k in 0..=count {
        let mut q = [0.0; MAX_JOINTS];
        if k > 0 {
            for (qi, m) in q.iter_mut().zip(&spread) {
                let u = ((rng.next_u64() >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
                *qi = (2.0 * u - 1.0) * m;
            }
        }
        if project_inside(limit_fn, &mut q[..n], margin) {
            out.push(q);
        }
    }
    out
}
