//! Event maps: the hourly event-level table `[24][H][W]` and the charging
//! stations, built from a procedural city, a real street graph or a file.

pub mod procedural;
pub mod profile;
pub mod raster;
pub mod street_graph;

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::config::{MapSource, WorldConfig};
use crate::error::{EnvError, Result};
use crate::rng::{stream_key, SplitMix64};
use raster::ClassWeights;

/// Version of the map file format written by [`EventMap::save`].
pub const MAP_FORMAT_VERSION: u32 = 1;

pub use crate::config::MAX_STATIONS;

/// The static part of a world: event levels per hour and cell, and stations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EventMap {
    /// File format version ([`MAP_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Grid points along x.
    pub width: usize,
    /// Grid points along y.
    pub height: usize,
    /// Levels 0..=4, index `(hour * height + j) * width + i`.
    pub levels: Vec<u8>,
    /// Charging stations (x, y) in grid coordinates.
    pub stations: Vec<[f32; 2]>,
    /// Where the map came from, in words (kept in saved files).
    pub provenance: String,
}

impl EventMap {
    /// Builds the map that `config` describes.
    pub fn build(config: &WorldConfig) -> Result<Self> {
        let m = &config.map;
        let (w, h) = (config.width, config.height);
        let weights = ClassWeights {
            local: m.weight_local,
            main: m.weight_main,
            federal: m.weight_federal,
        };
        let (segments, provenance) = match m.source {
            MapSource::File => {
                let map = Self::load(Path::new(&m.path))?;
                if (map.width, map.height) != (w, h) {
                    return Err(EnvError::Map(format!(
                        "map file `{}` is {} x {}, but the config asks for {w} x {h}; \
                         set width and height to the file's size",
                        m.path, map.width, map.height
                    )));
                }
                return Ok(map);
            }
            MapSource::Procedural => (
                procedural::city_segments(m.seed, m.centres, w, h),
                format!(
                    "procedural city (map seed {}, {} centres)",
                    m.seed, m.centres
                ),
            ),
            MapSource::StreetGraph => {
                let grid = street_graph::GridBox {
                    centre_lat: m.centre_lat,
                    centre_lon: m.centre_lon,
                    side_km: m.side_km,
                    width: w,
                    height: h,
                };
                (
                    street_graph::read_segments(Path::new(&m.path), grid)?,
                    format!(
                        "street graph `{}`, {} km box around ({}, {})",
                        m.path, m.side_km, m.centre_lat, m.centre_lon
                    ),
                )
            }
        };
        let score = raster::score_cells(&segments, weights, w, h);
        let static_levels = raster::levels_by_quartile(&score);
        let levels = profile::apply_profile(&static_levels, &m.hourly_profile);
        let stations = if config.random_stations > 0 {
            let mut rng = SplitMix64::new(stream_key(m.seed, 0x7374_6174)); // "stat"
            (0..config.random_stations)
                .map(|_| [rng.below(w as u64) as f32, rng.below(h as u64) as f32])
                .collect()
        } else {
            config.stations.clone()
        };
        Ok(Self {
            format_version: MAP_FORMAT_VERSION,
            width: w,
            height: h,
            levels,
            stations,
            provenance,
        })
    }

    /// Level of point (i, j) at `hour`.
    #[inline(always)]
    pub fn level(&self, hour: usize, i: usize, j: usize) -> u8 {
        self.levels[(hour * self.height + j) * self.width + i]
    }

    /// The station nearest to `p`, as its index and squared distance; the
    /// first of equally near ones; `None` without stations.
    #[inline]
    pub fn nearest_station(&self, p: [f32; 2]) -> Option<(usize, f32)> {
        // Track the index, not the offset: the running minimum then is one
        // `minss` and one `cmov` per station, a short chain (the distances
        // themselves are independent of each other).
        let (mut best, mut best_d2) = (0, f32::INFINITY);
        for (k, st) in self.stations.iter().enumerate() {
            let (dx, dy) = (st[0] - p[0], st[1] - p[1]);
            let d2 = dx * dx + dy * dy;
            best = if d2 < best_d2 { k } else { best };
            best_d2 = if d2 < best_d2 { d2 } else { best_d2 };
        }
        (!self.stations.is_empty()).then_some((best, best_d2))
    }

    /// The `[H][W]` level table of one hour.
    pub fn hour_levels(&self, hour: usize) -> &[u8] {
        let cells = self.width * self.height;
        &self.levels[hour * cells..(hour + 1) * cells]
    }

    /// Checks the table's size, levels and stations.
    pub fn validate(&self) -> Result<()> {
        if self.format_version != MAP_FORMAT_VERSION {
            return Err(EnvError::Map(format!(
                "map format version {} is not supported; expected {MAP_FORMAT_VERSION}",
                self.format_version
            )));
        }
        if self.width < 2 || self.height < 2 {
            return Err(EnvError::Map(format!(
                "map is {} x {}; expected at least 2 x 2",
                self.width, self.height
            )));
        }
        let want = 24 * self.width * self.height;
        if self.levels.len() != want {
            return Err(EnvError::Map(format!(
                "map holds {} levels; expected 24 x {} x {} = {want}",
                self.levels.len(),
                self.height,
                self.width
            )));
        }
        if let Some(bad) = self.levels.iter().find(|&&l| l > profile::MAX_LEVEL) {
            return Err(EnvError::Map(format!(
                "map holds level {bad}; expected levels 0..={}",
                profile::MAX_LEVEL
            )));
        }
        if self.stations.is_empty() {
            return Err(EnvError::Map(
                "map has no charging station; expected at least one".into(),
            ));
        }
        if self.stations.len() > MAX_STATIONS {
            return Err(EnvError::Map(format!(
                "map has {} charging stations; expected at most {MAX_STATIONS}",
                self.stations.len()
            )));
        }
        let (w, h) = ((self.width - 1) as f32, (self.height - 1) as f32);
        for (k, s) in self.stations.iter().enumerate() {
            if !(s[0].is_finite()
                && s[1].is_finite()
                && (0.0..=w).contains(&s[0])
                && (0.0..=h).contains(&s[1]))
            {
                return Err(EnvError::Map(format!(
                    "station {k} at {s:?} lies outside the map [0, {w}] x [0, {h}]"
                )));
            }
        }
        Ok(())
    }

    /// Writes the map as JSON, atomically (temp file, fsync, rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string(self).map_err(|e| EnvError::Map(e.to_string()))?;
        crate::files::write_atomically(path, text.as_bytes())
    }

    /// Reads and validates a map written by [`EventMap::save`].
    pub fn load(path: &Path) -> Result<Self> {
        let text = crate::files::read_text_limited(path, crate::files::MAP_FILE_LIMIT).map_err(
            |source| EnvError::Io {
                action: "could not read map file",
                path: path.to_path_buf(),
                source,
            },
        )?;
        let map: Self = serde_json::from_str(&text).map_err(|e| {
            EnvError::Map(format!("`{}` is not a valid map file: {e}", path.display()))
        })?;
        map.validate()?;
        Ok(map)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn procedural_map_has_all_levels_and_the_config_stations() {
        let map = EventMap::build(&WorldConfig::paper()).unwrap();
        map.validate().unwrap();
        let peak = map.hour_levels(17);
        for level in 0..=4u8 {
            assert!(
                peak.contains(&level),
                "level {level} missing at the peak hour"
            );
        }
        assert_eq!(map.stations, WorldConfig::paper().stations);
    }

    #[test]
    fn nearest_station_is_the_first_of_the_nearest() {
        let mut map = EventMap::build(&WorldConfig::paper()).unwrap();
        map.stations = vec![[10.0, 10.0], [2.0, 2.0], [0.0, 2.0], [1.0, 4.0]];
        // (1, 2) is 1 from stations 1 and 2, and 2 from station 3.
        assert_eq!(map.nearest_station([1.0, 2.0]), Some((1, 1.0)));
        assert_eq!(map.nearest_station([0.0, 3.0]), Some((2, 1.0)));
        assert_eq!(map.nearest_station([1.0, 3.5]), Some((3, 0.25)));
        assert_eq!(map.nearest_station([9.0, 10.0]), Some((0, 1.0)));
        map.stations.clear();
        assert_eq!(map.nearest_station([1.0, 1.0]), None);
    }

    /// Regression: a map file with millions of stations was accepted, and
    /// every step then searched all of them for each vehicle.
    #[test]
    fn a_map_with_more_stations_than_the_cap_is_refused() {
        let mut map = EventMap::build(&WorldConfig::paper()).unwrap();
        map.stations = vec![[1.0, 1.0]; MAX_STATIONS + 1];
        let err = map.validate().unwrap_err().to_string();
        assert!(
            err.contains("4097 charging stations") && err.contains("at most 4096"),
            "{err}"
        );
        let mut cfg = WorldConfig::paper();
        cfg.stations = vec![[1.0, 1.0]; MAX_STATIONS + 1];
        let err = cfg.validate().unwrap_err().to_string();
        assert!(err.contains("stations") && err.contains("4097"), "{err}");
    }

    #[test]
    fn random_stations_come_from_the_map_seed() {
        let cfg = WorldConfig::scale();
        let a = EventMap::build(&cfg).unwrap();
        let mut other = cfg.clone();
        other.map.seed = 9;
        let b = EventMap::build(&other).unwrap();
        assert_eq!(a.stations.len(), 16);
        assert_ne!(a.stations, b.stations);
        assert_eq!(a.stations, EventMap::build(&cfg).unwrap().stations);
    }

    #[test]
    fn save_and_load_round_trip() {
        let dir = std::env::temp_dir().join(format!("env-core-map-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("map.json");
        let map = EventMap::build(&WorldConfig::paper()).unwrap();
        map.save(&path).unwrap();
        assert_eq!(EventMap::load(&path).unwrap(), map);
        let mut cfg = WorldConfig::paper();
        cfg.map.source = MapSource::File;
        cfg.map.path = path.display().to_string();
        assert_eq!(EventMap::build(&cfg).unwrap(), map);
        cfg.width = 41;
        let err = EventMap::build(&cfg).unwrap_err().to_string();
        assert!(err.contains("40 x 40"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn corrupted_map_file_gives_a_clear_error() {
        let dir = std::env::temp_dir().join(format!("env-core-badmap-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("bad.json");
        std::fs::write(&path, "{\"width\": 3").unwrap();
        let err = EventMap::load(&path).unwrap_err().to_string();
        assert!(err.contains("not a valid map file"), "{err}");
        let mut map = EventMap::build(&WorldConfig::paper()).unwrap();
        map.levels[0] = 9;
        map.save(&path).unwrap();
        let err = EventMap::load(&path).unwrap_err().to_string();
        assert!(err.contains("level 9"), "{err}");
        let err = EventMap::load(&dir.join("missing.json"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("could not read map file"), "{err}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
