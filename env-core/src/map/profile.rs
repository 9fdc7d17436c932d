//! Hour-of-day scaling of the static event levels.

pub use crate::config::TNO_ROAD_TRANSPORT_PROFILE;

/// The highest event level a map holds (the paper's five levels 0..=4).
pub const MAX_LEVEL: u8 = 4;

/// Expands static levels (one per cell) into a `[24][cells]` hourly table:
/// level(h) = round(static * profile(h) / max(profile)), so the busiest hour
/// shows the static level and quiet hours fade towards 0.
pub fn apply_profile(static_levels: &[u8], profile: &[f64]) -> Vec<u8> {
    let peak = profile.iter().cloned().fold(0.0f64, f64::max);
    let mut out = Vec::with_capacity(24 * static_levels.len());
    for &p in profile.iter().take(24) {
        let factor = if peak > 0.0 { p / peak } else { 0.0 };
        out.extend(
            static_levels
                .iter()
                .map(|&s| ((s as f64 * factor).round() as u8).min(MAX_LEVEL)),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_mean_is_about_one() {
        let mean: f64 = TNO_ROAD_TRANSPORT_PROFILE.iter().sum::<f64>() / 24.0;
        assert!((mean - 1.0).abs() < 0.01, "{mean}");
    }

    #[test]
    fn peak_hour_keeps_static_levels_and_night_fades() {
        let levels = [0u8, 1, 2, 3, 4];
        let table = apply_profile(&levels, &TNO_ROAD_TRANSPORT_PROFILE);
        assert_eq!(table.len(), 24 * 5);
        assert_eq!(&table[17 * 5..18 * 5], &levels); // 17-18 h is the peak (2.08)
        assert_eq!(&table[3 * 5..4 * 5], &[0, 0, 0, 0, 0]); // 03-04 h: 0.05
                                                            // 08-09 h: 1.86 / 2.08 = 0.894 -> 4 * 0.894 = 3.58 -> 4
        assert_eq!(table[8 * 5 + 4], 4);
    }
}
