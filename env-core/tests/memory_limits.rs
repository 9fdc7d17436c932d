//! Settings too big for the machine get an error naming the setting before
//! anything is allocated. Regression: `VectorEnv(65536, "scale")` and a
//! large `render_cell_px` aborted the process (`memory allocation of N bytes
//! failed`), killing the Python interpreter with it.

use env_core::memory::allocation_limit;
use env_core::{VecWorld, World, WorldConfig};

fn big_map() -> WorldConfig {
    WorldConfig {
        width: 1024,
        height: 1024,
        ..WorldConfig::paper()
    }
}

#[test]
fn too_many_worlds_are_refused_by_num_envs() {
    // 65536 worlds of 1024 x 1024 points need far more than any machine has.
    let err = VecWorld::new(big_map(), 65_536, None)
        .err()
        .unwrap()
        .to_string();
    assert!(err.contains("invalid config field `num_envs`"), "{err}");
    assert!(
        err.contains("GB for 65536 worlds of 12 vehicles") && err.contains("lower num_envs"),
        "{err}"
    );
}

#[test]
fn a_picture_too_big_for_memory_is_refused_by_render_cell_px() {
    let world = World::new(WorldConfig {
        width: 2048,
        height: 2048,
        ..WorldConfig::paper()
    })
    .unwrap();
    let needed = (2048u128 * 64).pow(2) * 3; // 50 GB
    let result = env_core::render::render_rgb(&world, 64);
    if needed > u128::from(allocation_limit()) {
        let err = result.err().unwrap().to_string();
        assert!(
            err.contains("`render_cell_px`") && err.contains("131072 x 131072 picture"),
            "{err}"
        );
    } else {
        eprintln!("this machine may allocate {needed} bytes: nothing to refuse");
    }
}
