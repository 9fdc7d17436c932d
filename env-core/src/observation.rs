//! The fixed layout of a vehicle's observation and of the global state.
//!
//! Observation of vehicle i (float32, `obs_dim = 8 + P` values):
//!
//! | offset | size | content | range |
//! |---|---|---|---|
//! | 0 | 2 | position: 2 x / (W-1) - 1, 2 y / (H-1) - 1 | [-1, 1] |
//! | 2 | 3 | last action: v / S_max, sin phi, cos phi (zeros and cos = 1 after reset) | [-1, 1] |
//! | 5 | 1 | battery / b_max | [0, 1] |
//! | 6 | 2 | offset to the nearest station: dx / s, dy / s clipped, s = `station_offset_cells` (or W-1, H-1 when it is 0) | [-1, 1] |
//! | 8 | P | event patch: P = (2 ceil(l) + 1)^2 intensities tau / (MAX_LEVEL + noise_scale), row-major over dy then dx, centred on the vehicle's nearest grid point; 0 outside the sensing disk, outside the map, or for a stopped vehicle. With `patch_values = "share"` each value is divided by the number of vehicles covering that point | [0, 1] |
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

    /// The layout for sensing radius `l`.
    pub fn new(sensing_radius: f32) -> Self {
        let patch_radius = sensing_radius.ceil() as usize;
        let patch_side = 2 * patch_radius + 1;
        Self {
            patch_radius,
            patch_side,
            obs_dim: Self::PATCH + patch_side * patch_side,
        }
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
}
