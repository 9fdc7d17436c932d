//! Pictures of the world, drawn in Rust: event intensities as a heat map,
//! stations, sensing circles and vehicles coloured by battery. North is up.

use crate::world::World;

/// Heat-map stops from dark (no event) to bright (highest intensity).
const STOPS: [(f32, [f32; 3]); 5] = [
    (0.0, [18.0, 18.0, 40.0]),
    (0.25, [84.0, 22.0, 110.0]),
    (0.5, [188.0, 55.0, 84.0]),
    (0.75, [246.0, 140.0, 30.0]),
    (1.0, [252.0, 244.0, 130.0]),
];

/// Heat-map colour of x in [0, 1] (dark to bright).
pub fn heat(x: f32) -> [u8; 3] {
    let x = x.clamp(0.0, 1.0);
    let k = STOPS
        .iter()
        .position(|s| s.0 >= x)
        .unwrap_or(STOPS.len() - 1)
        .max(1);
    let ((x0, c0), (x1, c1)) = (STOPS[k - 1], STOPS[k]);
    let f = ((x - x0) / (x1 - x0)).clamp(0.0, 1.0);
    [0, 1, 2].map(|i| (c0[i] + f * (c1[i] - c0[i])) as u8)
}

/// Draws the world as an RGB image of `(H * cell_px) x (W * cell_px)`
/// pixels, row-major, 3 bytes a pixel. Returns (height, width, bytes), or an
/// error naming `render_cell_px` when the picture would not fit in memory
/// (checked before allocating; `cell_px` is clamped to 1..=64).
pub fn render_rgb(world: &World, cell_px: usize) -> crate::error::Result<(usize, usize, Vec<u8>)> {
    let c = world.config();
    let px = cell_px.clamp(1, 64);
    let (img_w, img_h) = (c.width * px, c.height * px);
    crate::memory::check_allocation(
        "render_cell_px",
        &format!("a {img_w} x {img_h} picture"),
        img_w as u128 * img_h as u128 * 3,
    )?;
    let mut grid = vec![0.0f32; c.width * c.height];
    world
        .intensity_grid(&mut grid)
        .expect("grid has W * H cells by construction");
    let top = 4.0 + c.noise_scale.max(1e-6);
    let mut img = vec![0u8; img_w * img_h * 3];
    let to_grid = |col: usize, row: usize| {
        let x = (col as f32 + 0.5) / px as f32 - 0.5;
        let y = (img_h as f32 - row as f32 - 0.5) / px as f32 - 0.5;
        (x, y)
    };
    for row in 0..img_h {
        let j = c.height - 1 - row / px;
        for col in 0..img_w {
            let i = col / px;
            let rgb = heat(grid[j * c.width + i] / top);
            img[(row * img_w + col) * 3..][..3].copy_from_slice(&rgb);
        }
    }
    let mut paint = |x: f32, y: f32, radius: f32, ring: bool, rgb: [u8; 3]| {
        let (cx, cy) = ((x + 0.5) * px as f32, img_h as f32 - (y + 0.5) * px as f32);
        let r = radius * px as f32;
        let reach = r.ceil() as i64 + 1;
        for dr in -reach..=reach {
            for dc in -reach..=reach {
                let (row, col) = (cy as i64 + dr, cx as i64 + dc);
                if row < 0 || col < 0 || row >= img_h as i64 || col >= img_w as i64 {
                    continue;
                }
                let (gx, gy) = to_grid(col as usize, row as usize);
                let d = ((gx - x).powi(2) + (gy - y).powi(2)).sqrt() * px as f32;
                let hit = if ring { (d - r).abs() < 0.75 } else { d <= r };
                if hit {
                    img[(row as usize * img_w + col as usize) * 3..][..3].copy_from_slice(&rgb);
                }
            }
        }
    };
    for s in &world.map().stations {
        paint(s[0], s[1], 0.6, false, [255, 255, 255]);
        paint(s[0], s[1], 0.6, true, [30, 30, 30]);
    }
    let cap = c.battery_capacity;
    for (v, p) in world.positions().iter().enumerate() {
        let alive = world.alive()[v];
        let fill = if alive {
            let f = (world.batteries()[v] / cap).clamp(0.0, 1.0);
            [(255.0 * (1.0 - f)) as u8, (220.0 * f) as u8, 60]
        } else {
            [128, 128, 128]
        };
        if alive {
            paint(p[0], p[1], c.sensing_radius, true, [120, 230, 255]);
        }
        paint(p[0], p[1], 0.45_f32.max(1.5 / px as f32), false, fill);
    }
    Ok((img_h, img_w, img))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::WorldConfig;

    #[test]
    fn render_has_the_grid_size_and_draws_vehicles_and_stations() {
        let mut w = World::new(WorldConfig::paper()).unwrap();
        w.place_vehicle(0, 0.0, 39.0).unwrap(); // top-left corner
        let (h, wd, img) = render_rgb(&w, 8).unwrap();
        assert_eq!((h, wd, img.len()), (320, 320, 320 * 320 * 3));
        // Vehicle 0 at (0, 39) is drawn at the top-left cell's centre, full battery: green.
        let at = |row: usize, col: usize| &img[(row * wd + col) * 3..][..3];
        assert_eq!(at(4, 4), &[0, 220, 60]);
        // Station (20, 20) is white at its cell centre: row (39 - 20) * 8 + 4.
        assert_eq!(at(19 * 8 + 4, 20 * 8 + 4), &[255, 255, 255]);
    }
}
