//! The embedded default map: a procedural city that needs no data files.
//!
//! It draws street segments the way a real city tends to have them, and
//! hands them to the same scoring as the real street graph
//! ([`super::raster`]): federal roads (`B`) radiate from each centre to the
//! map's edge, a main-street ring (`L`) circles each centre, main streets
//! cross the map on a coarse grid where the city is dense, and local streets
//! (`G`) fill the cells with a density that decays with the distance to the
//! nearest centre. Parks and outskirts stay without streets (level 0).

use super::raster::{Segment, StreetClass};
use crate::rng::{stream_key, SplitMix64};

/// Metres per grid cell assumed for segment lengths (the paper's 10 km box
/// over 40 points is 250 m a cell). Only relative scores matter.
const CELL_M: f64 = 250.0;

struct Centre {
    x: f64,
    y: f64,
    weight: f64,
}

/// Street segments of a procedural city on a `width` x `height` grid.
pub fn city_segments(seed: u64, centres: u32, width: usize, height: usize) -> Vec<Segment> {
    let mut rng = SplitMix64::new(stream_key(seed, 0x6369_7479)); // "city"
    let (w, h) = ((width - 1) as f64, (height - 1) as f64);
    let side = w.min(h);
    let centres: Vec<Centre> = (0..centres.max(1))
        .map(|k| Centre {
            x: rng.range(0.2 * w, 0.8 * w),
            y: rng.range(0.2 * h, 0.8 * h),
            weight: if k == 0 { 1.0 } else { rng.range(0.4, 0.8) },
        })
        .collect();
    let mut segs = Vec::new();
    let push = |segs: &mut Vec<Segment>, a: [f64; 2], b: [f64; 2], class| {
        let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        segs.push(Segment {
            from: a,
            to: b,
            length_m: len * CELL_M,
            class,
        });
    };
    let inside = |p: [f64; 2]| p[0] >= -0.5 && p[1] >= -0.5 && p[0] <= w + 0.5 && p[1] <= h + 0.5;

    for c in &centres {
        // Radial federal roads: slightly wandering polylines to the edge.
        let rays = 3 + rng.below(3);
        let offset = rng.range(0.0, std::f64::consts::TAU);
        for r in 0..rays {
            let mut angle = offset + std::f64::consts::TAU * r as f64 / rays as f64;
            let mut p = [c.x, c.y];
            while inside(p) {
                angle += rng.range(-0.15, 0.15);
                let q = [p[0] + 1.5 * angle.cos(), p[1] + 1.5 * angle.sin()];
                push(&mut segs, p, q, StreetClass::Federal);
                p = q;
            }
        }
        // A main-street ring around the centre.
        let radius = 0.12 * side * (0.6 + c.weight);
        let pieces = 24;
        for k in 0..pieces {
            let a0 = std::f64::consts::TAU * k as f64 / pieces as f64;
            let a1 = std::f64::consts::TAU * (k + 1) as f64 / pieces as f64;
            let p = [c.x + radius * a0.cos(), c.y + radius * a0.sin()];
            let q = [c.x + radius * a1.cos(), c.y + radius * a1.sin()];
            push(&mut segs, p, q, StreetClass::Main);
        }
    }

    let density = |x: f64, y: f64| -> f64 {
        centres
            .iter()
            .map(|c| {
                c.weight * (-((x - c.x).powi(2) + (y - c.y).powi(2)).sqrt() / (0.2 * side)).exp()
            })
            .sum::<f64>()
            .min(1.0)
    };

    // Main streets on a coarse grid, kept where the city is dense enough.
    let spacing = 6usize;
    for i in (spacing / 2..width).step_by(spacing) {
        for j in 0..height.saturating_sub(1) {
            let (x, y) = (i as f64, j as f64 + 0.5);
            if density(x, y) > 0.25 {
                push(
                    &mut segs,
                    [x, j as f64],
                    [x, j as f64 + 1.0],
                    StreetClass::Main,
                );
            }
        }
    }
    for j in (spacing / 2..height).step_by(spacing) {
        for i in 0..width.saturating_sub(1) {
            let (x, y) = (i as f64 + 0.5, j as f64);
            if density(x, y) > 0.25 {
                push(
                    &mut segs,
                    [i as f64, y],
                    [i as f64 + 1.0, y],
                    StreetClass::Main,
                );
            }
        }
    }

    // Local streets: short jittered blocks, denser near the centres.
    for j in 0..height {
        for i in 0..width {
            let d = density(i as f64, j as f64);
            let blocks = (4.0 * d).floor() as u64 + (rng.next_f64() < (4.0 * d).fract()) as u64;
            for _ in 0..blocks {
                let x = i as f64 + rng.range(-0.5, 0.5);
                let y = j as f64 + rng.range(-0.5, 0.5);
                let a = rng.range(0.0, std::f64::consts::PI);
                let l = rng.range(0.3, 0.8);
                push(
                    &mut segs,
                    [x, y],
                    [x + l * a.cos(), y + l * a.sin()],
                    StreetClass::Local,
                );
            }
        }
    }
    segs
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_city_other_seed_other_city() {
        let a = city_segments(1, 2, 40, 40);
        let b = city_segments(1, 2, 40, 40);
        let c = city_segments(2, 2, 40, 40);
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn city_has_all_three_street_classes() {
        let segs = city_segments(5, 1, 40, 40);
        for class in [StreetClass::Local, StreetClass::Main, StreetClass::Federal] {
            assert!(segs.iter().any(|s| s.class == class), "{class:?} missing");
        }
    }
}
