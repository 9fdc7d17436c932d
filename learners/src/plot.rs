//! A run's pictures, drawn with `plotters` in a font embedded in the binary
//! (DejaVu Sans, from the `dejavu` crate), so the main job needs no Python:
//!
//! - [`learning_curve_png`]: the execution phase's average reward, sensing
//!   and penalty per vehicle and step against env steps, with ticks, a
//!   title (algorithm, map, seed, steps) and the greedy and random fleets'
//!   rewards as reference lines;
//! - [`visit_map_png`]: where the vehicles went in an execution phase (the
//!   paper's Fig. 7) beside the map's mean event level, both in the
//!   perceptual viridis colour map with a colour bar, stations marked.
//!
//! Also the 3 x 5 pixel glyphs that stamp the band of `concomm eval --gif`.

use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

use env_core::files::encode_png;
use env_core::EventMap;

use crate::error::{LearnError, Result};
use crate::metrics::MetricsRow;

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

/// Draws `s` into an RGB picture `px` of width `w` (3 bytes a pixel,
/// row-major) with its top left at (x, y), each glyph pixel `scale` x
/// `scale`; pixels off the picture are skipped: the band of `concomm eval
/// --gif` (learners/src/animate.rs).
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

/// The font every chart is drawn in, registered with plotters once.
const FONT: &str = "sans-serif";

fn font_ready() -> Result<()> {
    static READY: OnceLock<bool> = OnceLock::new();
    let ok = *READY
        .get_or_init(|| register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok());
    if ok {
        Ok(())
    } else {
        Err(LearnError::Plot(
            "the embedded DejaVu Sans font could not be read".into(),
        ))
    }
}

fn plot_error(what: &str, e: impl std::fmt::Display) -> LearnError {
    LearnError::Plot(format!("{what}: {e}"))
}

/// Draws into a white RGB picture of `w` x `h` pixels and encodes it as PNG.
fn draw_png(
    what: &str,
    w: u32,
    h: u32,
    draw: impl FnOnce(&DrawingArea<BitMapBackend, Shift>) -> std::result::Result<(), String>,
) -> Result<Vec<u8>> {
    font_ready()?;
    let mut px = vec![255u8; w as usize * h as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut px, (w, h)).into_drawing_area();
        draw(&root).map_err(|e| plot_error(what, e))?;
        root.present().map_err(|e| plot_error(what, e))?;
    }
    Ok(encode_png(w as usize, h as usize, &px))
}

/// A reference fleet's execution-phase reward, drawn as a dashed line
/// across a learning curve.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reference {
    /// Legend entry, e.g. "greedy heuristic".
    pub name: &'static str,
    /// Its average reward per vehicle and step.
    pub avg_reward: f64,
}

const REWARD: RGBColor = RGBColor(31, 119, 180);
const SENSING: RGBColor = RGBColor(44, 160, 44);
const PENALTY: RGBColor = RGBColor(214, 39, 40);
const GREEDY: RGBColor = RGBColor(120, 120, 120);
const RANDOM: RGBColor = RGBColor(190, 150, 60);

/// The learning curve of `rows` as an 900 x 480 PNG: average reward,
/// sensing and penalty per vehicle and step against env steps, the
/// `references` as dashed lines, `title` above.
pub fn learning_curve_png(
    rows: &[MetricsRow],
    title: &str,
    references: &[Reference],
) -> Result<Vec<u8>> {
    let pick = |f: fn(&MetricsRow) -> f64| -> Vec<(f64, f64)> {
        rows.iter()
            .map(|r| (r.step as f64, f(r)))
            .filter(|p| p.1.is_finite())
            .collect()
    };
    let series = [
        (
            "average reward (sensing - penalty)",
            pick(|r| r.avg_reward),
            REWARD,
        ),
        ("sensing", pick(|r| r.sensing), SENSING),
        ("battery penalty", pick(|r| r.penalty), PENALTY),
    ];
    let ys = series
        .iter()
        .flat_map(|s| s.1.iter().map(|p| p.1))
        .chain(references.iter().map(|r| r.avg_reward))
        .chain([0.0]);
    let (lo, hi) = ys.fold((f64::MAX, f64::MIN), |(a, b), y| (a.min(y), b.max(y)));
    // Headroom above the lines for the legend (upper right).
    let (pad, headroom) = (((hi - lo) * 0.05).max(0.5), ((hi - lo) * 0.35).max(2.0));
    let x_end = rows.last().map(|r| r.step as f64).unwrap_or(1.0).max(1.0);
    draw_png("learning curve", 900, 480, |root| {
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let mut chart = ChartBuilder::on(root)
            .caption(title, (FONT, 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(55)
            .build_cartesian_2d(0.0..x_end, (lo - pad)..(hi + headroom))
            .map_err(e)?;
        chart
            .configure_mesh()
            .x_desc("env steps")
            .y_desc("per vehicle and step (execution phase)")
            .x_label_formatter(&|x| format!("{x:.0}"))
            .y_label_formatter(&|y| format!("{y:.0}"))
            .light_line_style(RGBColor(235, 235, 235))
            .label_style((FONT, 13))
            .draw()
            .map_err(e)?;
        for (k, r) in references.iter().enumerate() {
            let colour = if k == 0 { GREEDY } else { RANDOM };
            chart
                .draw_series(DashedLineSeries::new(
                    [(0.0, r.avg_reward), (x_end, r.avg_reward)],
                    8,
                    5,
                    colour.stroke_width(2),
                ))
                .map_err(e)?
                .label(format!("{} ({:.2})", r.name, r.avg_reward))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        for (name, points, colour) in series {
            let last = points.last().map(|p| p.1);
            chart
                .draw_series(LineSeries::new(points, colour.stroke_width(2)))
                .map_err(e)?
                .label(match last {
                    Some(v) => format!("{name} ({v:.2})"),
                    None => name.to_string(),
                })
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperRight)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font((FONT, 13))
            .draw()
            .map_err(e)
    })
}

/// Viridis at `x` in [0, 1]: a perceptually uniform colour map.
fn viridis(x: f64) -> RGBColor {
    ViridisRGB::get_color(x.clamp(0.0, 1.0))
}

/// One panel of [`visit_map_png`]: `values` (`[H * W]` row-major, y the row
/// index, north up) coloured by `colour(value / top)`, stations marked, a
/// colour bar in the value's units on its right.
fn grid_panel(
    area: &DrawingArea<BitMapBackend, Shift>,
    title: &str,
    values: &[f64],
    (w, h): (usize, usize),
    stations: &[[f32; 2]],
    scale: fn(f64) -> f64,
    bar_label: &str,
) -> std::result::Result<(), String> {
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    let top = values.iter().cloned().fold(0.0f64, f64::max).max(1e-9);
    let (map_area, bar_area) = area.split_horizontally(area.dim_in_pixel().0 - 95);
    let mut chart = ChartBuilder::on(&map_area)
        .caption(title, (FONT, 16))
        .margin(8)
        .x_label_area_size(30)
        .y_label_area_size(35)
        .build_cartesian_2d(-0.5..(w as f64 - 0.5), -0.5..(h as f64 - 0.5))
        .map_err(e)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (grid cells)")
        .y_desc("y (north up)")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0}"))
        .label_style((FONT, 12))
        .draw()
        .map_err(e)?;
    chart
        .draw_series((0..h).flat_map(|j| {
            (0..w).map(move |i| {
                let c = viridis(scale(values[j * w + i] / top));
                Rectangle::new(
                    [
                        (i as f64 - 0.5, j as f64 - 0.5),
                        (i as f64 + 0.5, j as f64 + 0.5),
                    ],
                    c.filled(),
                )
            })
        }))
        .map_err(e)?;
    chart
        .draw_series(
            stations
                .iter()
                .map(|s| Circle::new((s[0] as f64, s[1] as f64), 6, WHITE.filled())),
        )
        .map_err(e)?;
    chart
        .draw_series(
            stations
                .iter()
                .map(|s| Circle::new((s[0] as f64, s[1] as f64), 6, BLACK.stroke_width(2))),
        )
        .map_err(e)?;
    let mut bar = ChartBuilder::on(&bar_area)
        .margin_top(36)
        .margin_bottom(38)
        .margin_right(8)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..1.0, 0.0..top)
        .map_err(e)?;
    bar.configure_mesh()
        .disable_mesh()
        .disable_x_axis()
        .y_desc(bar_label)
        .y_label_formatter(&|v| {
            if top >= 10.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1}")
            }
        })
        .label_style((FONT, 12))
        .draw()
        .map_err(e)?;
    let steps = 100;
    bar.draw_series((0..steps).map(|k| {
        let (a, b) = (
            top * k as f64 / steps as f64,
            top * (k + 1) as f64 / steps as f64,
        );
        Rectangle::new(
            [(0.0, a), (1.0, b)],
            viridis(scale((a + b) / 2.0 / top)).filled(),
        )
    }))
    .map_err(e)?;
    Ok(())
}

/// Where the vehicles went (`visits`, `[H * W]` row-major, per grid point
/// over an execution phase) beside the map's mean event level over the day,
/// as a 1100 x 520 PNG: viridis, visits on a square-root scale (a few
/// stations draw most visits), stations as white circles, `title` above.
pub fn visit_map_png(visits: &[u64], map: &EventMap, title: &str) -> Result<Vec<u8>> {
    let (w, h) = (map.width, map.height);
    let cells = w * h;
    if visits.len() != cells || map.levels.len() < 24 * cells {
        return Err(LearnError::Plot(format!(
            "visit map: {} visit counts and {} level values for a {w} x {h} map; expected {cells} and {}",
            visits.len(),
            map.levels.len(),
            24 * cells
        )));
    }
    let visits: Vec<f64> = visits.iter().map(|&v| v as f64).collect();
    let levels: Vec<f64> = (0..cells)
        .map(|c| {
            (0..24)
                .map(|hour| map.levels[hour * cells + c] as f64)
                .sum::<f64>()
                / 24.0
        })
        .collect();
    draw_png("visit map", 1100, 520, |root| {
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        root.fill(&WHITE).map_err(e)?;
        let root = root.titled(title, (FONT, 18)).map_err(e)?;
        let (left, right) = root.split_horizontally(550);
        grid_panel(
            &left,
            "where the fleet went",
            &visits,
            (w, h),
            &map.stations,
            f64::sqrt,
            "visits (square-root scale)",
        )?;
        grid_panel(
            &right,
            "mean event level over the day",
            &levels,
            (w, h),
            &map.stations,
            |x| x,
            "level (0 to 4)",
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode(png: &[u8]) -> Vec<u8> {
        let mut reader = png::Decoder::new(std::io::Cursor::new(png))
            .read_info()
            .unwrap();
        let mut px = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut px).unwrap();
        px.truncate(info.buffer_size());
        px
    }

    fn size(png: &[u8]) -> (u32, u32) {
        assert_eq!(&png[1..4], b"PNG");
        (
            u32::from_be_bytes(png[16..20].try_into().unwrap()),
            u32::from_be_bytes(png[20..24].try_into().unwrap()),
        )
    }

    #[test]
    fn every_character_of_the_gif_band_has_a_glyph() {
        for text in [
            "STEP 0123456789 HOUR 12:00",
            "FULL",
            "EMPTY",
            "STATION",
            "SENSING",
        ] {
            for ch in text.chars().filter(|&c| c != ' ') {
                assert_ne!(glyph(ch), [0; 5], "no glyph for {ch:?} in {text:?}");
            }
        }
    }

    #[test]
    fn a_learning_curve_is_a_png_with_ink_in_every_series_colour() {
        let rows: Vec<MetricsRow> = (1..=20)
            .map(|k| MetricsRow {
                step: k * 200,
                sensing: 10.0 + k as f64 * 0.5,
                penalty: 2.0,
                avg_reward: 8.0 + k as f64 * 0.5,
                ..MetricsRow::default()
            })
            .collect();
        let refs = [
            Reference {
                name: "greedy heuristic",
                avg_reward: 15.3,
            },
            Reference {
                name: "random moves",
                avg_reward: -15.6,
            },
        ];
        let png = learning_curve_png(&rows, "ConComm, procedural map, seed 0, 4,000 steps", &refs)
            .unwrap();
        assert_eq!(size(&png), (900, 480));
        let px = decode(&png);
        for c in [REWARD, SENSING, PENALTY, GREEDY, RANDOM] {
            let hits = px.chunks_exact(3).filter(|p| p == &[c.0, c.1, c.2]).count();
            assert!(hits > 50, "colour {c:?} drawn on {hits} pixels");
        }
    }

    #[test]
    fn a_visit_map_marks_the_stations_and_refuses_mismatched_counts() {
        let map = EventMap::build(&env_core::WorldConfig::paper()).unwrap();
        let mut visits = vec![0u64; map.width * map.height];
        visits[5 * map.width + 7] = 100;
        let png = visit_map_png(&visits, &map, "visits").unwrap();
        assert_eq!(size(&png), (1100, 520));
        let px = decode(&png);
        let white = px.chunks_exact(3).filter(|p| p == &[255, 255, 255]).count();
        assert!(white > 0);
        let err = visit_map_png(&visits[1..], &map, "visits")
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected 1600"), "{err}");
    }
}
