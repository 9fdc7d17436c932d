//! The real street graph: a street-segment CSV (the columns of
//! `shared/data/vienna_street_edges.csv`: `edgecategory`, `length_m`,
//! `lon1`, `lat1`, `lon2`, `lat2`) cut to a square box and turned into grid
//! segments for [`super::raster`].

use std::path::Path;

use super::raster::{Segment, StreetClass};
use crate::error::{EnvError, Result};

/// Kilometres per degree of latitude (WGS84 mean near 48 degrees north).
const KM_PER_DEG_LAT: f64 = 110.574;
/// Kilometres per degree of longitude at the equator.
const KM_PER_DEG_LON_EQUATOR: f64 = 111.320;

/// The box cut from the street graph and the grid it is laid on.
#[derive(Clone, Copy, Debug)]
pub struct GridBox {
    /// Latitude of the box centre.
    pub centre_lat: f64,
    /// Longitude of the box centre.
    pub centre_lon: f64,
    /// Side of the square box in km.
    pub side_km: f64,
    /// Grid points along x (west to east).
    pub width: usize,
    /// Grid points along y (south to north).
    pub height: usize,
}

impl GridBox {
    /// Grid coordinates (x east, y north) of a WGS84 point, by an
    /// equirectangular projection around the box centre (error well under a
    /// cell for a 10 km box).
    pub fn to_grid(&self, lon: f64, lat: f64) -> [f64; 2] {
        let kx =
            (lon - self.centre_lon) * KM_PER_DEG_LON_EQUATOR * self.centre_lat.to_radians().cos();
        let ky = (lat - self.centre_lat) * KM_PER_DEG_LAT;
        let (cw, ch) = (
            self.side_km / self.width as f64,
            self.side_km / self.height as f64,
        );
        [
            (kx + self.side_km / 2.0) / cw - 0.5,
            (ky + self.side_km / 2.0) / ch - 0.5,
        ]
    }

    fn touches(&self, p: [f64; 2], q: [f64; 2]) -> bool {
        let (w, h) = (self.width as f64 - 0.5, self.height as f64 - 0.5);
        p[0].max(q[0]) >= -0.5 && p[0].min(q[0]) < w && p[1].max(q[1]) >= -0.5 && p[1].min(q[1]) < h
    }
}

/// The longest street segment a graph may hold: 100 km (the longest in the
/// Vienna graph is 924 m); a longer one is a unit or data error.
const MAX_SEGMENT_M: f64 = 100_000.0;

const REQUIRED: [&str; 6] = ["edgecategory", "length_m", "lon1", "lat1", "lon2", "lat2"];

/// Reads the CSV at `path` and returns the segments that touch the box.
pub fn read_segments(path: &Path, grid: GridBox) -> Result<Vec<Segment>> {
    let limit = crate::files::MAP_FILE_LIMIT;
    let text = crate::files::read_text_limited(path, limit).map_err(|source| EnvError::Io {
        action: "could not read street graph",
        path: path.to_path_buf(),
        source,
    })?;
    parse_segments(&text, grid).map_err(|e| EnvError::Map(format!("{}: {e}", path.display())))
}

/// Parses street-graph CSV text (see [`read_segments`]).
pub fn parse_segments(text: &str, grid: GridBox) -> std::result::Result<Vec<Segment>, String> {
    let mut lines = text.lines().enumerate();
    let header: Vec<&str> = match lines.next() {
        Some((_, h)) => h.trim().split(',').map(str::trim).collect(),
        None => return Err("the file is empty; expected a header line".into()),
    };
    let mut col = [0usize; 6];
    for (k, name) in REQUIRED.iter().enumerate() {
        col[k] = header.iter().position(|h| h == name).ok_or_else(|| {
            // Column names are echoed only when they look like names: the
            // first line of an arbitrary file is not repeated in an error.
            let names = header.len() <= 32
                && header.iter().all(|h| {
                    h.len() <= 32 && h.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_')
                });
            let found = if names {
                format!("found {header:?}")
            } else {
                "the first line is not a CSV header of column names".to_string()
            };
            format!("missing column `{name}`; expected columns {REQUIRED:?}, {found}")
        })?;
    }
    let mut segs = Vec::new();
    let mut rows = 0usize;
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        rows += 1;
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let get = |k: usize| -> std::result::Result<&str, String> {
            fields.get(col[k]).copied().ok_or_else(|| {
                format!(
                    "line {}: expected {} fields, found {}",
                    n + 1,
                    header.len(),
                    fields.len()
                )
            })
        };
        let num = |k: usize| -> std::result::Result<f64, String> {
            let s = get(k)?;
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    format!(
                        "line {}: column `{}` is `{s}`, expected a number",
                        n + 1,
                        REQUIRED[k]
                    )
                })
        };
        let class = match get(0)? {
            "G" => StreetClass::Local,
            "L" => StreetClass::Main,
            "B" => StreetClass::Federal,
            other => {
                return Err(format!(
                    "line {}: unknown edgecategory `{other}`; expected G, L or B",
                    n + 1
                ))
            }
        };
        let length_m = num(1)?;
        if length_m <= 0.0 {
            // A zero or negative length would add nothing or subtract from a street score.
            return Err(format!(
                "line {}: column `length_m` is {length_m}, expected a length above 0 metres",
                n + 1
            ));
        }
        if length_m > MAX_SEGMENT_M {
            return Err(format!(
                "line {}: column `length_m` is {}, expected at most {MAX_SEGMENT_M} metres (one street segment between two junctions)",
                n + 1,
                get(1)?
            ));
        }
        let coord = |k: usize, bound: f64| -> std::result::Result<f64, String> {
            let v = num(k)?;
            if v.abs() > bound {
                return Err(format!(
                    "line {}: column `{}` is {}, expected degrees in [-{bound}, {bound}]",
                    n + 1,
                    REQUIRED[k],
                    get(k)?
                ));
            }
            Ok(v)
        };
        let p = grid.to_grid(coord(2, 180.0)?, coord(3, 90.0)?);
        let q = grid.to_grid(coord(4, 180.0)?, coord(5, 90.0)?);
        if grid.touches(p, q) {
            segs.push(Segment {
                from: p,
                to: q,
                length_m,
                class,
            });
        }
    }
    if segs.is_empty() {
        return Err(format!(
            "no street segment of the {rows} rows lies in the {} km box around ({}, {})",
            grid.side_km, grid.centre_lat, grid.centre_lon
        ));
    }
    Ok(segs)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> GridBox {
        GridBox {
            centre_lat: 48.16,
            centre_lon: 16.33,
            side_km: 10.0,
            width: 40,
            height: 40,
        }
    }

    #[test]
    fn box_centre_maps_to_grid_centre_and_north_is_up() {
        let c = grid().to_grid(16.33, 48.16);
        assert!(
            (c[0] - 19.5).abs() < 1e-9 && (c[1] - 19.5).abs() < 1e-9,
            "{c:?}"
        );
        let north = grid().to_grid(16.33, 48.17);
        assert!(north[1] > c[1]);
        // 1 km east is 4 cells of 250 m.
        let east = grid().to_grid(16.33 + 1.0 / (111.320 * 48.16f64.to_radians().cos()), 48.16);
        assert!((east[0] - c[0] - 4.0).abs() < 1e-6, "{east:?}");
    }

    #[test]
    fn non_positive_and_nan_lengths_are_rejected_with_the_line() {
        // Regression: length_m = -5 was accepted and subtracted from street scores.
        let head = "edgecategory,length_m,lon1,lat1,lon2,lat2\n";
        for (len, want) in [
            ("-5", "expected a length above 0"),
            ("0", "above 0"),
            ("NaN", "expected a number"),
        ] {
            let csv = format!("{head}G,{len},16.33,48.16,16.331,48.161\n");
            let err = parse_segments(&csv, grid()).unwrap_err();
            assert!(
                err.contains("line 2") && err.contains("length_m") && err.contains(want),
                "{len}: {err}"
            );
        }
    }

    /// Regression: the error for a file that is not a street graph quoted
    /// its first line, whatever file it was.
    #[test]
    fn a_file_that_is_no_street_graph_is_not_quoted_back() {
        let err = parse_segments("root:x:0:0:secret words here\nmore\n", grid()).unwrap_err();
        assert!(
            err.contains("not a CSV header") && !err.contains("secret"),
            "{err}"
        );
        let err = parse_segments("edgecategory,length_m\n", grid()).unwrap_err();
        assert!(
            err.contains("missing column `lon1`") && err.contains("length_m"),
            "{err}"
        );
    }

    /// Regression: coordinates of 1e300 made `concomm train --map` spin
    /// forever; longitudes of 1e5 and lengths of 1e308 were accepted.
    #[test]
    fn coordinates_off_the_planet_and_absurd_lengths_are_rejected_with_the_line() {
        let head = "edgecategory,length_m,lon1,lat1,lon2,lat2\n";
        for (row, column) in [
            ("G,10,1e300,48.16,-1e300,48.161", "lon1"),
            ("G,10,16.33,48.16,1e5,48.161", "lon2"),
            ("G,10,16.33,-91,16.331,48.161", "lat1"),
            ("G,10,16.33,48.16,16.331,95", "lat2"),
            ("G,1e308,16.33,48.16,16.331,48.161", "length_m"),
        ] {
            let err = parse_segments(&format!("{head}{row}\n"), grid()).unwrap_err();
            assert!(
                err.contains("line 2") && err.contains(column) && err.contains("expected"),
                "{row}: {err}"
            );
        }
    }

    #[test]
    fn parses_rows_and_drops_segments_outside_the_box() {
        let csv = "node_from,node_to,edgecategory,length_m,lon1,lat1,lon2,lat2\n\
                   1,2,G,91.2,16.33,48.16,16.331,48.161\n\
                   3,4,B,50,10.0,40.0,10.001,40.001\n";
        let segs = parse_segments(csv, grid()).unwrap();
        assert_eq!(segs.len(), 1);
        assert_eq!(segs[0].class, StreetClass::Local);
        assert_eq!(segs[0].length_m, 91.2);
    }

    #[test]
    fn missing_column_is_named() {
        let err = parse_segments("a,b,length_m\n1,2,3\n", grid()).unwrap_err();
        assert!(err.contains("missing column `edgecategory`"), "{err}");
    }

    #[test]
    fn bad_number_and_unknown_class_name_the_line() {
        let head = "edgecategory,length_m,lon1,lat1,lon2,lat2\n";
        let err =
            parse_segments(&format!("{head}G,abc,16.3,48.1,16.3,48.1\n"), grid()).unwrap_err();
        assert!(err.contains("line 2") && err.contains("length_m"), "{err}");
        let err = parse_segments(&format!("{head}X,1,16.3,48.1,16.3,48.1\n"), grid()).unwrap_err();
        assert!(err.contains("unknown edgecategory `X`"), "{err}");
    }

    #[test]
    fn empty_box_is_an_error() {
        let csv = "edgecategory,length_m,lon1,lat1,lon2,lat2\nG,1,0.0,0.0,0.001,0.001\n";
        let err = parse_segments(csv, grid()).unwrap_err();
        assert!(err.contains("no street segment"), "{err}");
    }
}
