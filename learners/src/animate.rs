//! `concomm eval --gif`: one execution-phase episode of a saved policy as an
//! animated GIF, so a user can watch the fleet move.
//!
//! Each frame is the world's own picture (`env_core::render::render_rgb`,
//! the same one Python's `render()` returns: event intensity, stations,
//! sensing circles, vehicles coloured by battery) above a band with the step,
//! the hour and a legend. The `gif` crate encodes the frames, each with its
//! own 256-colour palette.

use std::path::Path;

use env_core::render::render_rgb;
use env_core::World;

use crate::error::{LearnError, Result};
use crate::eval::{watch_episode, EvalSetup};
use crate::networks::Networks;
use crate::plot::stamp;

/// Height in pixels of the band under the map (step, hour, legend).
pub const BAND_PX: usize = 28;
/// The longest side a frame's map is drawn at, in pixels: a cell is as many
/// pixels as fit (2 to 8), so the file stays small for big maps.
const MAX_SIDE_PX: usize = 480;
/// Time between frames, in hundredths of a second (10 frames a second).
const DELAY_CS: u16 = 10;
/// NeuQuant's sampling step (1 best, 30 fastest); 10 is the crate's advice.
const QUANTISER_SPEED: i32 = 10;

/// Pixels per grid cell for a map of `width` x `height` points.
pub fn cell_px(width: usize, height: usize) -> usize {
    (MAX_SIDE_PX / width.max(height).max(1)).clamp(2, 8)
}

/// One frame: the world's picture with the band under it. Returns (height,
/// width, RGB bytes).
pub fn frame(world: &World, px: usize) -> Result<(usize, usize, Vec<u8>)> {
    let (h, w, map) = render_rgb(world, px)?;
    let mut img = map;
    img.resize((h + BAND_PX) * w * 3, 0);
    img[h * w * 3..].fill(24); // dark, so the white stations' swatch shows
    let ink = [235, 235, 235];
    let (step, hour) = (world.step_count(), world.hour());
    stamp(
        &mut img,
        w,
        4,
        (h + 3) as i64,
        &format!("STEP {step} HOUR {hour:02}:00"),
        2,
        ink,
    );
    // The legend: a swatch of each colour and what it means.
    let swatches: [([u8; 3], &str); 4] = [
        ([0, 220, 60], "FULL"),
        ([255, 0, 60], "EMPTY"),
        ([255, 255, 255], "STATION"),
        ([120, 230, 255], "SENSING"),
    ];
    let (mut x, y) = (4usize, h + 16);
    for (rgb, name) in swatches {
        for dy in 0..8 {
            for dx in 0..8 {
                if x + dx < w {
                    img[((y + dy) * w + x + dx) * 3..][..3].copy_from_slice(&rgb);
                }
            }
        }
        stamp(&mut img, w, (x + 10) as i64, (y + 2) as i64, name, 1, ink);
        x += 14 + 4 * name.len();
    }
    Ok((h + BAND_PX, w, img))
}

/// Writes the episode of `seed` under `setup` (its world, map and steps) as
/// an animated GIF at `path`, atomically; returns the number of frames (the
/// reset and one per step taken).
pub fn episode_gif(nets: &Networks, setup: &EvalSetup, seed: u64, path: &Path) -> Result<usize> {
    let px = cell_px(setup.world.width, setup.world.height);
    let (h, w) = (setup.world.height * px + BAND_PX, setup.world.width * px);
    let too_big = |what: &str| LearnError::Usage(format!("--gif: {what}"));
    let (w16, h16) = (
        u16::try_from(w).map_err(|_| too_big("the map is too wide for a GIF"))?,
        u16::try_from(h).map_err(|_| too_big("the map is too tall for a GIF"))?,
    );
    let mut bytes = Vec::new();
    let mut frames = 0usize;
    {
        let gif_err = |e: gif::EncodingError| LearnError::Usage(format!("--gif: {e}"));
        let mut encoder = gif::Encoder::new(&mut bytes, w16, h16, &[]).map_err(gif_err)?;
        encoder.set_repeat(gif::Repeat::Infinite).map_err(gif_err)?;
        watch_episode(nets, setup, seed, &mut |world| {
            let (_, _, rgb) = frame(world, px)?;
            let mut f = gif::Frame::from_rgb_speed(w16, h16, &rgb, QUANTISER_SPEED);
            f.delay = DELAY_CS;
            encoder.write_frame(&f).map_err(gif_err)?;
            frames += 1;
            Ok(())
        })?;
    }
    env_core::files::write_atomically(path, &bytes)?;
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_shrink_for_big_maps_within_two_to_eight_pixels() {
        assert_eq!(cell_px(40, 40), 8);
        assert_eq!(cell_px(80, 80), 6);
        assert_eq!(cell_px(2048, 10), 2);
    }

    #[test]
    fn a_frame_is_the_worlds_picture_above_a_band() {
        let world = World::new(env_core::WorldConfig::paper()).unwrap();
        let (h, w, img) = frame(&world, 4).unwrap();
        let (mh, mw, map) = render_rgb(&world, 4).unwrap();
        assert_eq!((h, w), (mh + BAND_PX, mw));
        assert_eq!(
            &img[..map.len()],
            &map[..],
            "the map part is render_rgb's picture"
        );
        assert!(img[map.len()..].contains(&235), "the band has text");
    }
}
