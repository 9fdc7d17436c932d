//! Small pictures of a run, drawn without a plotting library: the learning
//! curve (execution-phase average reward, sensing and penalty per step) and
//! the vehicle visit heat map (the paper's Figure 7), as PNG files.

use env_core::files::encode_png;
use env_core::render::heat;

/// 3 x 5 pixel glyphs for labels, legends and axis titles: digits, '-',
/// '.', ':', '/', 'k', the capitals the charts and animations use, and space. Each row's bits are
/// its pixels, left (4) to right (1).
fn glyph(c: char) -> [u8; 5] {
    match c {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '-' => [0, 0, 7, 0, 0],
        '.' => [0, 0, 0, 0, 2],
        'k' => [4, 5, 6, 5, 5],
        'A' => [2, 5, 7, 5, 5],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'L' => [4, 4, 4, 4, 7],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'Y' => [5, 5, 2, 2, 2],
        'B' => [6, 5, 6, 5, 6],
        'F' => [7, 4, 6, 4, 4],
        'M' => [5, 7, 7, 5, 5],
        'U' => [5, 5, 5, 5, 7],
        ':' => [0, 2, 0, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        _ => [0; 5],
    }
}

const INK: [u8; 3] = [40, 40, 40];

struct Canvas {
    w: usize,
    h: usize,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Self {
            w,
            h,
            px: vec![255; w * h * 3],
        }
    }

    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[(y as usize * self.w + x as usize) * 3..][..3].copy_from_slice(&c);
        }
    }

    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3]) {
        let steps = (x1 - x0).abs().max((y1 - y0).abs()).max(1);
        for s in 0..=steps {
            let x = x0 + (x1 - x0) * s / steps;
            let y = y0 + (y1 - y0) * s / steps;
            self.set(x, y, c);
            self.set(x, y + 1, c);
        }
    }

    fn text(&mut self, x: i64, y: i64, s: &str, scale: i64, colour: [u8; 3]) {
        stamp(&mut self.px, self.w, x, y, s, scale, colour);
    }
}

/// Draws `s` into an RGB picture `px` of width `w` (3 bytes a pixel,
/// row-major) with its top left at (x, y), each glyph pixel `scale` x
/// `scale`; pixels off the picture are skipped. The charts' labels and the
/// stamps of `concomm eval --gif`.
pub fn stamp(px: &mut [u8], w: usize, x: i64, y: i64, s: &str, scale: i64, colour: [u8; 3]) {
    let h = px.len() / (3 * w.max(1));
    for (k, ch) in s.chars().enumerate() {
        for (row, bits) in glyph(ch).iter().enumerate() {
            for col in 0..3 {
                if bits & (4 >> col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let (px_x, px_y) = (
                            x + (k as i64 * 4 + col) * scale + dx,
                            y + row as i64 * scale + dy,
                        );
                        if px_x >= 0 && px_y >= 0 && (px_x as usize) < w && (px_y as usize) < h {
                            px[(px_y as usize * w + px_x as usize) * 3..][..3]
                                .copy_from_slice(&colour);
                        }
                    }
                }
            }
        }
    }
}

fn label(v: f64) -> String {
    if v.abs() >= 10_000.0 {
        format!("{:.0}k", v / 1000.0)
    } else if v.abs() >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

/// One line of a chart: its legend name (capitals, digits and spaces), its
/// (x, y) points and RGB colour.
pub struct Series {
    /// Legend entry.
    pub name: &'static str,
    /// Points in data units.
    pub points: Vec<(f64, f64)>,
    /// Line colour.
    pub colour: [u8; 3],
}

/// Titles of a chart's axes (capitals, digits and spaces).
pub struct Axes {
    /// Under the x axis.
    pub x: &'static str,
    /// Above the y axis.
    pub y: &'static str,
}

/// A line chart of several series sharing axes, as PNG: the x axis is
/// labelled at its ends, the y axis at its ends and at 0, the axes carry
/// their titles, and a legend in the top right names each series in its
/// colour.
pub fn line_chart_png(series: &[Series], axes: &Axes, width: usize, height: usize) -> Vec<u8> {
    let mut c = Canvas::new(width, height);
    let pts = series.iter().flat_map(|s| s.points.iter());
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, 0.0f64, 0.0f64);
    for &(x, y) in pts {
        if x.is_finite() && y.is_finite() {
            x0 = x0.min(x);
            x1 = x1.max(x);
            y0 = y0.min(y);
            y1 = y1.max(y);
        }
    }
    if x0 >= x1 {
        x1 = x0 + 1.0;
    }
    if y0 >= y1 {
        y1 = y0 + 1.0;
    }
    let (left, right, top, bottom) = (60i64, width as i64 - 20, 20i64, height as i64 - 40);
    let map = |x: f64, y: f64| {
        let px = left as f64 + (x - x0) / (x1 - x0) * (right - left) as f64;
        let py = bottom as f64 - (y - y0) / (y1 - y0) * (bottom - top) as f64;
        (px as i64, py as i64)
    };
    let grey = [170, 170, 170];
    c.line((left, top), (left, bottom), grey);
    c.line((left, bottom), (right, bottom), grey);
    let zero = map(x0, 0.0).1;
    c.line((left, zero), (right, zero), [215, 215, 215]);
    for (v, y) in [(y1, top), (0.0, zero), (y0, bottom)] {
        c.text(4, y - 5, &label(v), 2, INK);
    }
    c.text(left, bottom + 12, &label(x0), 2, INK);
    let xl = label(x1);
    c.text(right - xl.len() as i64 * 8, bottom + 12, &xl, 2, INK);
    let title_x = (left + right) / 2 - axes.x.len() as i64 * 4;
    c.text(title_x, bottom + 12, axes.x, 2, INK);
    c.text(left + 8, 4, axes.y, 2, INK);
    for s in series {
        for pair in s.points.windows(2) {
            c.line(
                map(pair[0].0, pair[0].1),
                map(pair[1].0, pair[1].1),
                s.colour,
            );
        }
    }
    // The legend last, over the lines, on a white box so it stays readable.
    let longest = series.iter().map(|s| s.name.len()).max().unwrap_or(0) as i64;
    let (box_w, row_h) = (longest * 8 + 34, 14i64);
    let (bx, by) = (right - box_w - 4, top + 4);
    for y in by..by + row_h * series.len() as i64 + 4 {
        for x in bx..bx + box_w {
            c.set(x, y, [255, 255, 255]);
        }
    }
    for (k, s) in series.iter().enumerate() {
        let y = by + 4 + k as i64 * row_h;
        c.line((bx + 4, y + 4), (bx + 20, y + 4), s.colour);
        c.text(bx + 26, y, s.name, 2, s.colour);
    }
    encode_png(width, height, &c.px)
}

/// A heat map of `values` (`[H * W]` row-major, y = row index, north up),
/// scaled to its maximum, `cell_px` pixels a cell, as PNG.
pub fn heatmap_png(values: &[u64], w: usize, h: usize, cell_px: usize) -> Vec<u8> {
    let top = values.iter().copied().max().unwrap_or(0).max(1) as f32;
    let (iw, ih) = (w * cell_px, h * cell_px);
    let mut px = vec![0u8; iw * ih * 3];
    for row in 0..ih {
        let j = h - 1 - row / cell_px;
        for col in 0..iw {
            let v = values[j * w + col / cell_px] as f32 / top;
            px[(row * iw + col) * 3..][..3].copy_from_slice(&heat(v.sqrt()));
        }
    }
    encode_png(iw, ih, &px)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_character_of_the_chart_titles_has_a_glyph() {
        for text in [
            "REWARD",
            "SENSING",
            "PENALTY",
            "ENV STEPS",
            "PER VEHICLE STEP",
        ] {
            for ch in text.chars().filter(|&c| c != ' ') {
                assert_ne!(glyph(ch), [0; 5], "no glyph for {ch:?} in {text:?}");
            }
        }
    }

    #[test]
    fn charts_and_heatmaps_are_png_files_of_the_asked_size() {
        let line = Series {
            name: "REWARD",
            points: vec![(0.0, -3.0), (10.0, 5.0)],
            colour: [200, 0, 0],
        };
        let axes = Axes {
            x: "ENV STEPS",
            y: "PER VEHICLE STEP",
        };
        let png = line_chart_png(&[line], &axes, 320, 200);
        assert_eq!(&png[1..4], b"PNG");
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 320);
        assert_eq!(u32::from_be_bytes(png[20..24].try_into().unwrap()), 200);
        let png = heatmap_png(&[0, 1, 2, 3], 2, 2, 5);
        assert_eq!(&png[1..4], b"PNG");
        assert_eq!(u32::from_be_bytes(png[16..20].try_into().unwrap()), 10);
    }
}
