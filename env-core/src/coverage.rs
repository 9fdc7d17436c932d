//! Coverage: which event points each vehicle senses at a step, how many
//! vehicles sense each one, and each vehicle's share (the paper's eqs. 6
//! and 7). [`crate::World`] calls it once per step and reset, after it has
//! moved the vehicles and written the rest of each observation.
//!
//! A step is three passes over the fleet, each its own function so that
//! each inner loop has few values live and keeps them in registers (one
//! function for all three spilled its pointers to the stack; splitting it
//! made the world's step about 10% faster):
//! 1. [`Coverage::list`]: the points within each vehicle's sensing radius;
//! 2. [`Coverage::visit`]: each listed point's intensity (drawn when the
//!    first vehicle reaches it) and cover count, and, for intensity
//!    patches (`patch_values = intensity`), its patch value;
//! 3. [`Coverage::share`]: once every cover count is final, each vehicle's
//!    share of what it covers, and, for share patches, the patch values.

use std::array::from_fn;

use crate::math::div4;

/// What the world knows about one event point at the current epoch.
/// Eight bytes, not twelve: a batch of worlds holds more point caches than
/// the core's cache, and each step touches a few lines of each.
#[derive(Clone, Copy, Debug)]
struct PointCache {
    /// Intensity tau_e(t).
    tau: f32,
    /// Number of running vehicles covering the point (at most the fleet
    /// size, which the config keeps at 4096 or below).
    cover: u16,
    /// Epoch the two values belong to; stale when it differs.
    epoch: u16,
}

/// The map's size and each vehicle's patch: what [`Coverage::list`] needs
/// to know which points a vehicle at (x, y) senses.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PatchGrid {
    /// Map width W and height H in points.
    pub width: usize,
    pub height: usize,
    /// Patch radius in points; the patch is `side x side`, side = 2 r + 1.
    pub radius: usize,
    /// The sensing radius, squared: a point inside the patch is sensed
    /// when its squared distance is at most this.
    pub sensing_radius2: f32,
}

impl PatchGrid {
    fn side(&self) -> usize {
        2 * self.radius + 1
    }
}

/// One covered point of a vehicle: the point and its cell in the
/// vehicle's patch. One array of pairs rather than two arrays keeps one
/// pointer and one bound fewer live in the listing loop.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Covered {
    point: u32,
    slot: u32,
}

/// The per-point cache and each vehicle's list of covered points.
#[derive(Clone, Debug)]
pub(crate) struct Coverage {
    /// Per-point cache stamped with `epoch`, so nothing is cleared per step.
    epoch: u16,
    points: Vec<PointCache>,
    /// Indices of the points each vehicle covers, vehicle after vehicle;
    /// vehicle v's run is `covered[start[v]..start[v + 1]]`.
    covered: Vec<Covered>,
    start: Vec<u32>,
}

impl Coverage {
    /// Room for a map of `cells` points and `vehicles` patches of
    /// `side x side` cells.
    pub fn new(cells: usize, vehicles: usize, side: usize) -> Self {
        let stale = PointCache {
            tau: 0.0,
            cover: 0,
            epoch: 0,
        };
        Self {
            epoch: 0,
            points: vec![stale; cells],
            covered: vec![Covered::default(); vehicles * side * side],
            start: vec![0; vehicles + 1],
        }
    }

    /// Bytes held on the heap.
    pub fn heap_bytes(&self) -> usize {
        self.points.capacity() * size_of::<PointCache>()
            + self.covered.capacity() * size_of::<Covered>()
            + self.start.capacity() * 4
    }

    /// The intensity cached for point `idx` at this epoch, if a vehicle
    /// covers it.
    pub fn cached_intensity(&self, idx: usize) -> Option<f32> {
        let p = &self.points[idx];
        (p.epoch == self.epoch).then_some(p.tau)
    }

    /// Pass 1: starts a new epoch (every cached point goes stale) and lists
    /// the points within the sensing radius of each vehicle at `pos` that
    /// is `alive`, row by row, each with its cell in the vehicle's patch.
    #[inline(never)]
    pub fn list(&mut self, grid: &PatchGrid, pos: &[[f32; 2]], alive: &[bool]) {
        self.epoch = self.epoch.wrapping_add(1);
        if self.epoch == 0 {
            // The epoch wrapped (every 65,535 senses): clear the stamps so
            // that no stale entry matches (a few microseconds).
            self.points.iter_mut().for_each(|p| p.epoch = 0);
            self.epoch = 1;
        }
        // A slice, not `&mut Vec`: a store through a Vec's buffer might
        // alias its own header as far as the compiler knows, so it would
        // reload the pointer and length after every store.
        let covered = &mut self.covered[..];
        let mut next = 0usize;
        for (v, &[x, y]) in pos.iter().enumerate() {
            self.start[v] = next as u32;
            if !alive[v] {
                continue;
            }
            // Positions are >= 0, so adding 0.5 and truncating rounds.
            let (ci, cj) = ((x + 0.5) as i64, (y + 0.5) as i64);
            let at = Vehicle { x, y, ci, cj };
            next = match grid.side() {
                // With the side known at compile time, the listing unrolls
                // into a few instructions a point.
                3 => list_patch_of_side::<3>(covered, next, &at, grid),
                5 => list_patch_of_side::<5>(covered, next, &at, grid),
                7 => list_patch_of_side::<7>(covered, next, &at, grid),
                _ => list_patch(covered, next, &at, grid),
            };
        }
        self.start[pos.len()] = next as u32;
    }

    /// Pass 2: each listed point, vehicle by vehicle and in each vehicle's
    /// row-major order. The first vehicle to reach a point this epoch draws
    /// its intensity with `intensity(idx)`; every vehicle adds one to its
    /// cover count and, with a `patch_scale`, writes `tau * patch_scale`
    /// into its patch: the cells `patch_offset..` of its `obs_dim` values
    /// in `obs`, which must be zero where no point is covered. Returns the
    /// team sensing reward (the sum of tau over the covered points) and
    /// their number.
    #[inline(never)]
    pub fn visit(
        &mut self,
        mut intensity: impl FnMut(usize) -> f32,
        patch_scale: Option<f32>,
        obs: &mut [f32],
        obs_dim: usize,
        patch_offset: usize,
    ) -> (f32, u32) {
        let (epoch, points) = (self.epoch, &mut self.points[..]);
        let mut team = 0.0f32;
        let mut covered_points = 0u32;
        for (v, o) in obs.chunks_exact_mut(obs_dim).enumerate() {
            let run = self.start[v] as usize..self.start[v + 1] as usize;
            let patch = &mut o[patch_offset..];
            for &Covered { point, slot } in &self.covered[run] {
                let idx = point as usize;
                let p = &mut points[idx];
                // Within an epoch a point's cover only grows, so a stale
                // point is exactly one no vehicle has covered yet.
                let tau = if p.epoch != epoch {
                    let tau = intensity(idx);
                    *p = PointCache {
                        tau,
                        cover: 1,
                        epoch,
                    };
                    team += tau;
                    covered_points += 1;
                    tau
                } else {
                    p.cover += 1;
                    p.tau
                };
                if let Some(scale) = patch_scale {
                    patch[slot as usize] = tau * scale;
                }
            }
        }
        (team, covered_points)
    }

    /// Pass 3, once every cover count is final: each vehicle's sensing
    /// share, the sum of tau_e / cover_e over the points it covers (eq. 7),
    /// into `shares` when given; with a `patch_scale`, it writes each
    /// covered patch cell as `tau * patch_scale / cover` (the patch's share
    /// values: then [`Coverage::visit`] need not write the patch).
    #[inline(never)]
    pub fn share(
        &self,
        patch_scale: Option<f32>,
        mut shares: Option<&mut [f32]>,
        obs: &mut [f32],
        obs_dim: usize,
        patch_offset: usize,
    ) {
        for (v, o) in obs.chunks_exact_mut(obs_dim).enumerate() {
            let run = self.start[v] as usize..self.start[v + 1] as usize;
            let patch = &mut o[patch_offset..];
            let mut share = 0.0f32;
            // Four points at a time: the divisions are what this pass costs,
            // and `div4` costs about what one scalar division does. Its
            // quotients are the same, and the share adds them in the same
            // order, so the result is the same bit for bit. (A point appears
            // once in a vehicle's run, so a quad's 4 patch cells differ.)
            let mut quads = self.covered[run].chunks_exact(4);
            for quad in &mut quads {
                let p: [&PointCache; 4] = from_fn(|k| &self.points[quad[k].point as usize]);
                let cover: [f32; 4] = from_fn(|k| p[k].cover as f32);
                let tau: [f32; 4] = from_fn(|k| p[k].tau);
                let quotient = div4(tau, cover);
                for q in quotient {
                    share += q;
                }
                if let Some(scale) = patch_scale {
                    let value: [f32; 4] = from_fn(|k| tau[k] * scale);
                    for (c, s) in quad.iter().zip(div4(value, cover)) {
                        patch[c.slot as usize] = s;
                    }
                }
            }
            for &Covered { point, slot } in quads.remainder() {
                let p = &self.points[point as usize];
                let cover = p.cover as f32;
                share += p.tau / cover;
                if let Some(scale) = patch_scale {
                    patch[slot as usize] = p.tau * scale / cover;
                }
            }
            if let Some(shares) = shares.as_deref_mut() {
                shares[v] = share;
            }
        }
    }

    /// The points vehicle `v` covers, as (point index, patch cell), in the
    /// order the passes visit them.
    #[cfg(test)]
    fn covered_by(&self, v: usize) -> Vec<(u32, u32)> {
        let run = self.start[v] as usize..self.start[v + 1] as usize;
        self.covered[run]
            .iter()
            .map(|c| (c.point, c.slot))
            .collect()
    }
}

/// A vehicle's position and its nearest point (ci, cj), the middle of its
/// patch.
struct Vehicle {
    x: f32,
    y: f32,
    ci: i64,
    cj: i64,
}

/// Lists the points of `at`'s patch that lie on the map and within the
/// sensing radius into `covered` from `next` on, row by row; returns the
/// new end. Without a branch per point: whether a point is inside depends
/// on the vehicle's fractional position, which no predictor guesses. Each
/// point is written at `next`, which moves on only when it is inside
/// (`covered` has room for every whole patch).
fn list_patch(covered: &mut [Covered], mut next: usize, at: &Vehicle, grid: &PatchGrid) -> usize {
    let (width, height, r) = (grid.width as i64, grid.height as i64, grid.radius as i64);
    let (side, l2) = (grid.side(), grid.sensing_radius2);
    let Vehicle { x, y, ci, cj } = *at;
    // The rows and columns on the map (half-open: an inclusive range's
    // loop checks an extra flag per point).
    let (i_lo, i_end) = ((ci - r).max(0), (ci + r + 1).min(width));
    for j in (cj - r).max(0)..(cj + r + 1).min(height) {
        let ddy = j as f32 - y;
        let row = (j * width) as usize;
        let slot_row = ((j - cj + r) as usize) * side;
        for i in i_lo..i_end {
            let ddx = i as f32 - x;
            let inside = ddx * ddx + ddy * ddy <= l2;
            covered[next] = Covered {
                point: (row + i as usize) as u32,
                slot: (slot_row + (i - ci + r) as usize) as u32,
            };
            next += inside as usize;
        }
    }
    next
}

/// [`list_patch`] for a patch of side `SIDE`: the same points in the same
/// order, from the same roundings (each column's and each row's squared
/// offset is computed once, as the same product). A column or row off the
/// map gets an infinite squared offset, so none of its points is inside;
/// their entries are written and overwritten like any outside point's.
#[inline(always)]
fn list_patch_of_side<const SIDE: usize>(
    covered: &mut [Covered],
    next: usize,
    at: &Vehicle,
    grid: &PatchGrid,
) -> usize {
    let r = SIDE as i64 / 2;
    let Vehicle { x, y, ci, cj } = *at;
    let square_on_map = |k: i64, size: usize, from: f32| {
        let d = k as f32 - from;
        if (0..size as i64).contains(&k) {
            d * d
        } else {
            f32::INFINITY
        }
    };
    let dx2: [f32; SIDE] = from_fn(|k| square_on_map(ci - r + k as i64, grid.width, x));
    let dy2: [f32; SIDE] = from_fn(|k| square_on_map(cj - r + k as i64, grid.height, y));
    // The point of the patch's first cell, as u32 arithmetic that wraps
    // when that cell is off the map (those entries are never kept).
    let corner = ((cj - r) * grid.width as i64 + ci - r) as u32;
    let out = &mut covered[next..next + SIDE * SIDE];
    let mut n = 0;
    for (dj, &dy2) in dy2.iter().enumerate() {
        let row = corner.wrapping_add((dj * grid.width) as u32);
        for (di, &dx2) in dx2.iter().enumerate() {
            out[n] = Covered {
                point: row.wrapping_add(di as u32),
                slot: (dj * SIDE + di) as u32,
            };
            n += (dx2 + dy2 <= grid.sensing_radius2) as usize;
        }
    }
    next + n
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::SplitMix64;

    /// The points within the radius, by testing every cell of the patch
    /// with a branch: the reference for the branch-free listing.
    fn covered_by_reference(grid: &PatchGrid, [x, y]: [f32; 2]) -> Vec<(u32, u32)> {
        let r = grid.radius as i64;
        let (ci, cj) = ((x + 0.5) as i64, (y + 0.5) as i64);
        let mut out = Vec::new();
        for dj in -r..=r {
            for di in -r..=r {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i >= grid.width as i64 || j >= grid.height as i64 {
                    continue;
                }
                let (ddx, ddy) = (i as f32 - x, j as f32 - y);
                if ddx * ddx + ddy * ddy <= grid.sensing_radius2 {
                    let slot = (dj + r) as usize * grid.side() + (di + r) as usize;
                    out.push(((j * grid.width as i64 + i) as u32, slot as u32));
                }
            }
        }
        out
    }

    #[test]
    fn listing_matches_the_reference_at_edges_integers_and_random_positions() {
        // Patch sides 3, 5 and 7 take the unrolled listings, 9 the general
        // one; radius 2.5 has a patch wider than its disk needs.
        for (radius, sensing_radius2, disk) in
            [(1, 1.0, 5), (2, 4.0, 13), (3, 6.25, 21), (4, 16.0, 49)]
        {
            let grid = PatchGrid {
                width: 11,
                height: 9,
                radius,
                sensing_radius2,
            };
            let mut rng = SplitMix64::new(5);
            // Corners, integer points (squared distance exactly r^2 on the
            // axes), half-way points, and random positions.
            let mut pos = vec![
                [0.0, 0.0],
                [10.0, 8.0],
                [5.0, 4.0],
                [0.5, 8.0],
                [10.0, 0.5],
                [3.5, 2.5],
            ];
            pos.extend((0..300).map(|_| [rng.range(0.0, 10.0) as f32, rng.range(0.0, 8.0) as f32]));
            let alive: Vec<bool> = (0..pos.len()).map(|v| v % 7 != 3).collect();
            let mut coverage = Coverage::new(grid.width * grid.height, pos.len(), grid.side());
            coverage.list(&grid, &pos, &alive);
            for (v, &p) in pos.iter().enumerate() {
                let expected = if alive[v] {
                    covered_by_reference(&grid, p)
                } else {
                    vec![]
                };
                assert_eq!(
                    coverage.covered_by(v),
                    expected,
                    "radius {radius}, vehicle {v} at {p:?}"
                );
            }
            assert_eq!(
                coverage.covered_by(2).len(),
                disk,
                "the disk of radius^2 {sensing_radius2}"
            );
        }
    }

    #[test]
    fn shares_split_each_point_among_the_vehicles_that_cover_it() {
        let grid = PatchGrid {
            width: 6,
            height: 6,
            radius: 1,
            sensing_radius2: 1.0,
        };
        // Vehicles 0 and 1 share point (2, 2); vehicle 2 is dead there.
        let pos = [[2.0, 2.0], [3.0, 2.0], [2.0, 2.0]];
        let alive = [true, true, false];
        let (obs_dim, patch_offset) = (11, 2);
        let mut obs = vec![0.0; 3 * obs_dim];
        let mut coverage = Coverage::new(36, 3, 3);
        coverage.list(&grid, &pos, &alive);
        let tau = |idx: usize| idx as f32;
        let (team, covered) = coverage.visit(tau, Some(0.5), &mut obs, obs_dim, patch_offset);
        // With `patch_values = intensity` the visit's patch is final.
        let patch0 = &obs[patch_offset..patch_offset + 9];
        assert_eq!(
            [patch0[4], patch0[5], patch0[1], patch0[0]],
            [7.0, 7.5, 4.0, 0.0]
        );
        // Vehicle 0 covers 8, 13, 14, 15, 20; vehicle 1 adds 9, 16, 21.
        assert_eq!(covered, 8);
        assert_eq!(
            team,
            [8, 13, 14, 15, 20, 9, 16, 21].iter().sum::<usize>() as f32
        );
        let mut shares = vec![-1.0; 3];
        coverage.share(
            Some(0.5),
            Some(&mut shares),
            &mut obs,
            obs_dim,
            patch_offset,
        );
        assert_eq!(
            shares,
            [
                8.0 + 13.0 + 7.0 + 7.5 + 20.0,
                7.0 + 9.0 + 7.5 + 16.0 + 21.0,
                0.0
            ]
        );
        // Vehicle 0's patch centre is point 14 (shared), its right cell 15
        // (shared), its top cell 8 (its own).
        let patch0 = &obs[patch_offset..patch_offset + 9];
        assert_eq!([patch0[4], patch0[5], patch0[1]], [3.5, 3.75, 4.0]);
        assert!(
            obs[2 * obs_dim..].iter().all(|&o| o == 0.0),
            "a dead vehicle senses nothing"
        );
        assert_eq!(coverage.cached_intensity(14), Some(14.0));
        assert_eq!(coverage.cached_intensity(0), None);
    }

    #[test]
    fn regression_epoch_wrap_leaves_no_stale_point_looking_fresh() {
        let grid = PatchGrid {
            width: 4,
            height: 4,
            radius: 1,
            sensing_radius2: 2.0,
        };
        let mut coverage = Coverage::new(16, 1, 3);
        let mut obs = vec![0.0; 9];
        coverage.list(&grid, &[[1.0, 1.0]], &[true]);
        coverage.visit(|_| 1.0, None, &mut obs, 9, 0);
        // Jump to the last epoch before the counter wraps: point 5, cached
        // at epoch 1, must not match the epoch the wrap starts again at.
        coverage.epoch = u16::MAX;
        coverage.list(&grid, &[[3.0, 3.0]], &[true]);
        assert_eq!(coverage.epoch, 1);
        assert_eq!(coverage.cached_intensity(5), None);
    }
}
