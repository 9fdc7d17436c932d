//! The fixed layout of a vehicle's observation and of the global state.
//!
//! Observation of vehicle i (float32, `obs_dim = 8 + P + 4 K (+ N) (+ 2) (+ 1) (+ G^2) (+ 2 R)` values):
//!
//! | offset | size | content | range |
//! |---|---|---|---|
//! | 0 | 2 | position: 2 x / (W-1) - 1, 2 y / (H-1) - 1 | [-1, 1] |
//! | 2 | 3 | last action: v / S_max, sin phi, cos phi (zeros and cos = 1 after reset) | [-1, 1] |
//! | 5 | 1 | battery / b_max | [0, 1] |
//! | 6 | 2 | offset to the nearest station: dx / s, dy / s clipped, s = `station_offset_cells` (or W-1, H-1 when it is 0) | [-1, 1] |
//! | 8 | P | event patch: P = (2 ceil(l) + 1)^2 intensities tau / (MAX_LEVEL + noise_scale), row-major over dy then dx, centred on the vehicle's nearest grid point; 0 outside the sensing disk, outside the map, or for a stopped vehicle. With `patch_values = "share"` each value is divided by the number of vehicles covering that point | [0, 1] |
//! | 8 + P | 4 K | position features (`position_features` = K, default 0): sin 2^k pi x, cos 2^k pi x, sin 2^k pi y, cos 2^k pi y of the position above, for k = 0 .. K-1 | [-1, 1] |
//! | 8 + P + 4 K | N | (`agent_id = true`, default false) one-hot of the vehicle's index i | [0, 1] |
//! | 8 + P + 4 K (+ N) | 2 | (`hour_features = true`, default false) sin, cos of 2 pi h / 24, h the hour of the day | [-1, 1] |
//! | 8 + P + 4 K (+ N) (+ 2) | 1 | (`battery_slack = true`, default false) (b - reserve(d)) / b_max clipped, reserve the battery shield's ([`crate::shield::reserve`]) at the distance d to the nearest station; 0 without a station | [-1, 1] |
//! | 8 + P + 4 K (+ N) (+ 2) (+ 1) | G^2 | (`seen_map = G`, default 0) the fleet's map of what it has sensed, the same for every vehicle: cell (r, q) of a G x G cut of the map (row r of cells from y = 0, cells of points j G / H = r and i G / W = q, row-major) holds the mean of tau / (MAX_LEVEL + noise_scale) over the points the fleet covered in it at the latest step it covered any, 0 before that in the episode ([`crate::WorldConfig::seen_map`]) | [0, 1] |
//! | 8 + P + 4 K (+ N) (+ 2) (+ 1) (+ G^2) | 2 R | (`recent_path = R`, default 0) the vehicle's recent path: for k = 1 .. R, (x(t-k) - x(t)) / (k S_max), (y(t-k) - y(t)) / (k S_max) clipped, the start position standing in for steps before the episode's first ([`crate::WorldConfig::recent_path`]) | [-1, 1] |
//!
//! The patch holds exactly the events the vehicle covers at this step, with
//! the intensities its reward was computed from.
//!
//! Global state: the N observations concatenated in vehicle order
//! (`N * obs_dim` values), for centralised critics.

/// Offsets and sizes of the observation parts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ObservationLayout {
    /// Patch half side, ceil(l).
    pub patch_radius: usize,
    /// Patch side, 2 ceil(l) + 1.
    pub patch_side: usize,
    /// Number K of position-feature frequencies (4 K values after the patch).
    pub position_features: usize,
    /// Length of the one-hot vehicle index after the features (N or 0).
    pub agent_id: usize,
    /// Length of the hour of the day after the index (2 or 0).
    pub hour_features: usize,
    /// Length of the battery slack after the hour (1 or 0).
    pub battery_slack: usize,
    /// Side G of the fleet's seen map after the slack (G x G values, or 0).
    pub seen_map: usize,
    /// Steps R of the vehicle's recent path after the seen map (2 R
    /// values, or 0).
    pub recent_path: usize,
    /// Total length of one observation.
    pub obs_dim: usize,
}

impl ObservationLayout {
    /// Offset of the position (2 values).
    pub const POSITION: usize = 0;
    /// Offset of the last action (3 values).
    pub const LAST_ACTION: usize = 2;
    /// Offset of the battery (1 value).
    pub const BATTERY: usize = 5;
    /// Offset of the nearest-station offset (2 values).
    pub const STATION: usize = 6;
    /// Offset of the event patch.
    pub const PATCH: usize = 8;

    /// The layout for sensing radius `l`, without position features.
    pub fn new(sensing_radius: f32) -> Self {
        let patch_radius = sensing_radius.ceil() as usize;
        let patch_side = 2 * patch_radius + 1;
        Self {
            patch_radius,
            patch_side,
            position_features: 0,
            agent_id: 0,
            hour_features: 0,
            battery_slack: 0,
            seen_map: 0,
            recent_path: 0,
            obs_dim: Self::PATCH + patch_side * patch_side,
        }
    }

    /// The layout of a world's observations.
    pub fn for_config(config: &crate::WorldConfig) -> Self {
        let base = Self::new(config.sensing_radius);
        let agent_id = if config.agent_id {
            config.num_vehicles
        } else {
            0
        };
        let hour_features = if config.hour_features { 2 } else { 0 };
        let battery_slack = usize::from(config.battery_slack);
        Self {
            position_features: config.position_features,
            agent_id,
            hour_features,
            battery_slack,
            seen_map: config.seen_map,
            recent_path: config.recent_path,
            obs_dim: base.obs_dim
                + 4 * config.position_features
                + agent_id
                + hour_features
                + battery_slack
                + config.seen_map * config.seen_map
                + 2 * config.recent_path,
            ..base
        }
    }

    /// Offset of the hour of the day (after the vehicle index).
    pub fn hour_offset(&self) -> usize {
        self.agent_id_offset() + self.agent_id
    }

    /// Offset of the battery slack (after the hour).
    pub fn slack_offset(&self) -> usize {
        self.hour_offset() + self.hour_features
    }

    /// Offset of the fleet's seen map (after the slack).
    pub fn seen_map_offset(&self) -> usize {
        self.slack_offset() + self.battery_slack
    }

    /// Offset of the vehicle's recent path (after the seen map).
    pub fn recent_path_offset(&self) -> usize {
        self.seen_map_offset() + self.seen_map * self.seen_map
    }

    /// Writes the recent path of a vehicle now at `now` into `out` (2 R
    /// values): `trail` holds where it was 1 .. R steps ago, newest first;
    /// step k's offset is divided by k `max_speed`, the farthest it can
    /// have gone, and clipped to [-1, 1].
    pub fn write_recent_path(out: &mut [f32], trail: &[[f32; 2]], now: [f32; 2], max_speed: f32) {
        for (k, (o, p)) in out.chunks_exact_mut(2).zip(trail).enumerate() {
            let reach = (k + 1) as f32 * max_speed;
            o[0] = ((p[0] - now[0]) / reach).clamp(-1.0, 1.0);
            o[1] = ((p[1] - now[1]) / reach).clamp(-1.0, 1.0);
        }
    }

    /// The seen map's cell of grid point (i, j) on a `width x height` map:
    /// row j G / H of cells, column i G / W, row-major.
    pub fn seen_map_cell(&self, i: usize, j: usize, width: usize, height: usize) -> usize {
        let g = self.seen_map;
        (j * g / height) * g + i * g / width
    }

    /// The battery slack of a vehicle with `battery` at `distance` from its
    /// nearest station (`None` without a station): (b - reserve) / b_max,
    /// clipped to [-1, 1]; 0 without a station.
    pub fn slack_value(battery: f32, distance: Option<f32>, c: &crate::WorldConfig) -> f32 {
        distance.map_or(0.0, |d| {
            ((battery - crate::shield::reserve(d, c)) / c.battery_capacity).clamp(-1.0, 1.0)
        })
    }

    /// The hour-of-day features of `hour` (0..=23): sin and cos of 2 pi h / 24.
    pub fn hour_values(hour: u32) -> [f32; 2] {
        let (s, c) = (std::f32::consts::TAU * hour as f32 / 24.0).sin_cos();
        [s, c]
    }

    /// Offset of the one-hot vehicle index (after the position features).
    pub fn agent_id_offset(&self) -> usize {
        self.features_offset() + 4 * self.position_features
    }

    /// Offset of the position features (after the patch).
    pub fn features_offset(&self) -> usize {
        Self::PATCH + self.patch_side * self.patch_side
    }

    /// Writes the position features of `position` (the observed one, in
    /// [-1, 1]) into `out` (4 K values).
    pub fn write_position_features(out: &mut [f32], position: [f32; 2]) {
        for (k, f) in out.chunks_exact_mut(4).enumerate() {
            let w = std::f32::consts::PI * (1u32 << k) as f32;
            let (sx, cx) = (w * position[0]).sin_cos();
            let (sy, cy) = (w * position[1]).sin_cos();
            f.copy_from_slice(&[sx, cx, sy, cy]);
        }
    }
}

/// What a vehicle observes about itself: every part of its observation
/// before the event patch, already scaled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SelfState {
    /// Position 2 x / (W-1) - 1, 2 y / (H-1) - 1.
    pub position: [f32; 2],
    /// Last action: v / S_max, sin phi, cos phi.
    pub last_action: [f32; 3],
    /// Battery / b_max.
    pub battery: f32,
    /// Offset to the nearest station, scaled and clipped to [-1, 1].
    pub station: [f32; 2],
}

impl ObservationLayout {
    /// Writes `s` into the first [`ObservationLayout::PATCH`] values of one
    /// observation, at the named offsets.
    pub fn write_self_state(o: &mut [f32], s: &SelfState) {
        o[Self::POSITION..Self::POSITION + 2].copy_from_slice(&s.position);
        o[Self::LAST_ACTION..Self::LAST_ACTION + 3].copy_from_slice(&s.last_action);
        o[Self::BATTERY] = s.battery;
        o[Self::STATION..Self::STATION + 2].copy_from_slice(&s.station);
    }

    /// The offset from `(x, y)` to `station` (the nearest one), divided by
    /// `scale` (per axis) and clipped to [-1, 1]; zeros without a station.
    pub fn station_offset(station: Option<[f32; 2]>, x: f32, y: f32, scale: [f32; 2]) -> [f32; 2] {
        let Some(st) = station else {
            return [0.0, 0.0];
        };
        [
            ((st[0] - x) / scale[0]).clamp(-1.0, 1.0),
            ((st[1] - y) / scale[1]).clamp(-1.0, 1.0),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_layout_is_33_values() {
        let l = ObservationLayout::new(2.0);
        assert_eq!((l.patch_side, l.obs_dim), (5, 33));
        assert_eq!(ObservationLayout::new(1.5).patch_side, 5);
        assert_eq!(ObservationLayout::new(0.5).patch_side, 3);
    }

    #[test]
    fn position_features_follow_the_patch_and_double_in_frequency() {
        let cfg = crate::WorldConfig {
            position_features: 3,
            ..crate::WorldConfig::paper()
        };
        let l = ObservationLayout::for_config(&cfg);
        assert_eq!((l.features_offset(), l.obs_dim), (33, 45));
        let mut f = [0.0f32; 12];
        ObservationLayout::write_position_features(&mut f, [0.5, -1.0]);
        let pi = std::f32::consts::PI;
        let expect = [
            (pi * 0.5).sin(),
            (pi * 0.5).cos(),
            (-pi).sin(),
            (-pi).cos(),
            (2.0 * pi * 0.5).sin(),
            (2.0 * pi * 0.5).cos(),
            (-2.0 * pi).sin(),
            (-2.0 * pi).cos(),
            (4.0 * pi * 0.5).sin(),
            (4.0 * pi * 0.5).cos(),
            (-4.0 * pi).sin(),
            (-4.0 * pi).cos(),
        ];
        assert_eq!(f, expect);
        assert_eq!(
            ObservationLayout::for_config(&crate::WorldConfig::paper()).obs_dim,
            33
        );
    }

    #[test]
    fn self_state_lands_at_the_documented_offsets() {
        let mut o = [9.0f32; 10];
        let s = SelfState {
            position: [0.1, 0.2],
            last_action: [0.3, 0.4, 0.5],
            battery: 0.6,
            station: [0.7, 0.8],
        };
        ObservationLayout::write_self_state(&mut o, &s);
        assert_eq!(o, [0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 9.0, 9.0]);
    }

    #[test]
    fn station_offset_points_at_the_station_and_clips() {
        let o = ObservationLayout::station_offset(Some([2.0, 3.0]), 1.0, 1.0, [8.0, 8.0]);
        assert_eq!(o, [1.0 / 8.0, 2.0 / 8.0]);
        let far = ObservationLayout::station_offset(Some([30.0, 1.0]), 1.0, 1.0, [8.0, 8.0]);
        assert_eq!(far, [1.0, 0.0]);
        let none = ObservationLayout::station_offset(None, 1.0, 1.0, [8.0, 8.0]);
        assert_eq!(none, [0.0, 0.0]);
    }
}
