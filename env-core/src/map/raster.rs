//! Scoring street segments onto the grid. The procedural city and the real
//! street graph both pass through here, so they are scored the same way.

/// Street class of a segment, as in the Vienna street graph (`edgecategory`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StreetClass {
    /// `G`: local street.
    Local,
    /// `L`: main street.
    Main,
    /// `B`: federal road.
    Federal,
}

/// A straight street segment in grid coordinates: event point (i, j) is the
/// centre of the cell [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// Start point (x, y).
    pub from: [f64; 2],
    /// End point (x, y).
    pub to: [f64; 2],
    /// Length in metres (scores are length x class weight).
    pub length_m: f64,
    /// Street class.
    pub class: StreetClass,
}

/// Per-class score weights (per metre).
#[derive(Clone, Copy, Debug)]
pub struct ClassWeights {
    /// Weight of class `G`.
    pub local: f64,
    /// Weight of class `L`.
    pub main: f64,
    /// Weight of class `B`.
    pub federal: f64,
}

impl ClassWeights {
    fn of(&self, c: StreetClass) -> f64 {
        match c {
            StreetClass::Local => self.local,
            StreetClass::Main => self.main,
            StreetClass::Federal => self.federal,
        }
    }
}

/// Sub-segment length in cells used when splitting a segment over cells.
/// 0.05 of a cell keeps the per-cell length error under 5 %.
const SAMPLE_STEP: f64 = 0.05;

/// Score of every cell (row-major, index j * width + i): the sum over the
/// parts of segments inside the cell of length x class weight.
pub fn score_cells(
    segments: &[Segment],
    weights: ClassWeights,
    width: usize,
    height: usize,
) -> Vec<f64> {
    let mut score = vec![0.0f64; width * height];
    for s in segments {
        let (dx, dy) = (s.to[0] - s.from[0], s.to[1] - s.from[1]);
        let cells_long = (dx * dx + dy * dy).sqrt();
        let pieces = ((cells_long / SAMPLE_STEP).ceil() as usize).max(1);
        let w = weights.of(s.class) * s.length_m / pieces as f64;
        for k in samples_inside(s, pieces, width, height) {
            let f = (k as f64 + 0.5) / pieces as f64;
            let (x, y) = (s.from[0] + f * dx, s.from[1] + f * dy);
            let (i, j) = ((x + 0.5).floor(), (y + 0.5).floor());
            if i >= 0.0 && j >= 0.0 && (i as usize) < width && (j as usize) < height {
                score[j as usize * width + i as usize] += w;
            }
        }
    }
    score
}

/// The sample indices k of `s` (of `pieces`) that can fall inside the grid:
/// the rest would be dropped by the bounds check anyway, so skipping them
/// changes no score, and a segment thousands of km long (a bad coordinate
/// in a street graph) costs as much as one across the grid instead of
/// spinning for hours. Two samples of margin on each side cover rounding.
fn samples_inside(
    s: &Segment,
    pieces: usize,
    width: usize,
    height: usize,
) -> std::ops::Range<usize> {
    let n = pieces as f64;
    // Where sample k lies: from + (k + 0.5) / n * d, inside [-0.5, size - 0.5).
    let range = |from: f64, d: f64, size: usize| -> (f64, f64) {
        let (lo, hi) = (-0.5, size as f64 - 0.5);
        if d == 0.0 {
            return if (lo..hi).contains(&from) {
                (f64::NEG_INFINITY, f64::INFINITY)
            } else {
                (f64::INFINITY, f64::NEG_INFINITY)
            };
        }
        let a = (lo - from) / d * n - 0.5;
        let b = (hi - from) / d * n - 0.5;
        (a.min(b), a.max(b))
    };
    let (ax, bx) = range(s.from[0], s.to[0] - s.from[0], width);
    let (ay, by) = range(s.from[1], s.to[1] - s.from[1], height);
    let (first, last) = (ax.max(ay).floor() - 2.0, bx.min(by).ceil() + 2.0);
    if matches!(
        first.partial_cmp(&last),
        None | Some(std::cmp::Ordering::Greater)
    ) {
        return 0..0;
    }
    // `as` saturates: -inf and negatives become 0, +inf becomes usize::MAX.
    (first as usize).min(pieces)..(last as usize).min(pieces)
}

/// Static levels 1..=4 by quartiles of the non-zero scores, 0 where the
/// score is 0 (no street). A cell's quartile is the share of non-zero cells
/// scoring strictly less than it, so equal scores always get equal levels.
pub fn levels_by_quartile(score: &[f64]) -> Vec<u8> {
    let mut nonzero: Vec<f64> = score.iter().cloned().filter(|&s| s > 0.0).collect();
    nonzero.sort_by(|a, b| a.total_cmp(b));
    let n = nonzero.len();
    score
        .iter()
        .map(|&s| {
            if s <= 0.0 {
                0
            } else {
                let below = nonzero.partition_point(|&v| v < s);
                1 + ((4 * below) / n).min(3) as u8
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: ClassWeights = ClassWeights {
        local: 1.0,
        main: 3.0,
        federal: 6.0,
    };

    #[test]
    fn a_segment_inside_one_cell_scores_length_times_weight() {
        let s = Segment {
            from: [1.9, 2.0],
            to: [2.1, 2.0],
            length_m: 50.0,
            class: StreetClass::Main,
        };
        let score = score_cells(&[s], W, 4, 4);
        assert!((score[2 * 4 + 2] - 150.0).abs() < 1e-9);
        assert!((score.iter().sum::<f64>() - 150.0).abs() < 1e-9);
    }

    #[test]
    fn a_segment_across_cells_splits_its_length() {
        // From x = 0 to x = 2 at y = 0: half a cell in cell 0, one in cell 1, half in cell 2.
        let s = Segment {
            from: [0.0, 0.0],
            to: [2.0, 0.0],
            length_m: 200.0,
            class: StreetClass::Local,
        };
        let score = score_cells(&[s], W, 3, 1);
        assert!((score[0] - 50.0).abs() < 1e-6, "{score:?}");
        assert!((score[1] - 100.0).abs() < 1e-6, "{score:?}");
        assert!((score[2] - 50.0).abs() < 1e-6, "{score:?}");
    }

    #[test]
    fn parts_outside_the_grid_are_dropped() {
        let s = Segment {
            from: [-5.0, 0.0],
            to: [-1.0, 0.0],
            length_m: 10.0,
            class: StreetClass::Federal,
        };
        assert!(score_cells(&[s], W, 3, 3).iter().all(|&v| v == 0.0));
    }

    /// Every sample of every piece, with no skipping: the reference the
    /// skipping in [`score_cells`] must match bit for bit.
    fn score_cells_naive(segments: &[Segment], width: usize, height: usize) -> Vec<f64> {
        let mut score = vec![0.0f64; width * height];
        for s in segments {
            let (dx, dy) = (s.to[0] - s.from[0], s.to[1] - s.from[1]);
            let pieces = (((dx * dx + dy * dy).sqrt() / SAMPLE_STEP).ceil() as usize).max(1);
            let w = W.of(s.class) * s.length_m / pieces as f64;
            for k in 0..pieces {
                let f = (k as f64 + 0.5) / pieces as f64;
                let (x, y) = (s.from[0] + f * dx, s.from[1] + f * dy);
                let (i, j) = ((x + 0.5).floor(), (y + 0.5).floor());
                if i >= 0.0 && j >= 0.0 && (i as usize) < width && (j as usize) < height {
                    score[j as usize * width + i as usize] += w;
                }
            }
        }
        score
    }

    #[test]
    fn skipping_samples_outside_the_grid_changes_no_score() {
        let mut rng = crate::rng::SplitMix64::new(7);
        let mut segs = Vec::new();
        for _ in 0..400 {
            let mut point = || [rng.range(-10.0, 20.0), rng.range(-10.0, 20.0)];
            let (from, mut to) = (point(), point());
            if segs.len() % 4 == 0 {
                to[0] = from[0]; // vertical, horizontal: the d = 0 branch
            } else if segs.len() % 4 == 1 {
                to[1] = from[1];
            }
            segs.push(Segment {
                from,
                to,
                length_m: 1.0 + segs.len() as f64,
                class: StreetClass::Main,
            });
        }
        let (fast, naive) = (
            score_cells(&segs, W, 12, 9),
            score_cells_naive(&segs, 12, 9),
        );
        assert!(fast
            .iter()
            .zip(&naive)
            .all(|(a, b)| a.to_bits() == b.to_bits()));
        assert!(fast.iter().sum::<f64>() > 0.0);
    }

    /// Regression: a street-graph row with a coordinate of 1e300 made
    /// `concomm train --map` spin forever, sampling a segment across the
    /// planet 0.05 cells at a time.
    #[test]
    fn a_segment_far_longer_than_the_grid_samples_only_inside_it() {
        let s = Segment {
            from: [-1e12, 2.0],
            to: [1e12, 2.5],
            length_m: 10.0,
            class: StreetClass::Local,
        };
        let pieces = ((2e12f64 / SAMPLE_STEP).ceil()) as usize;
        let inside = samples_inside(&s, pieces, 10, 10);
        assert!(inside.len() < 1000, "{inside:?}");
        let huge = Segment {
            from: [-1e300, 2.0],
            to: [1e300, 2.0],
            ..s
        };
        assert!(score_cells(&[huge], W, 10, 10)
            .iter()
            .all(|v| v.is_finite()));
    }

    #[test]
    fn quartile_levels_split_nonzero_scores_evenly() {
        let score: Vec<f64> = (0..9).map(|v| v as f64).collect(); // 0, then 1..8
        let levels = levels_by_quartile(&score);
        assert_eq!(levels[0], 0);
        for l in 1..=4u8 {
            assert_eq!(levels.iter().filter(|&&v| v == l).count(), 2, "{levels:?}");
        }
        assert_eq!(levels_by_quartile(&[0.0, 0.0]), vec![0, 0]);
    }
}
