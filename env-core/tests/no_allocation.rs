//! `World::step` (and `step_unit`), `observe` and `aggregate_messages` allocate nothing:
//! counted with a counting allocator, per thread, so that the test harness's
//! own threads (which may allocate at any time on a loaded machine) do not
//! count. The world spawns no threads, so this thread sees all of its work.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use env_core::{World, WorldConfig};

struct Counting;

thread_local! {
    // Const-initialised: reading it never allocates, so it is safe inside alloc.
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    ALLOCATIONS.with(|c| c.set(c.get() + 1));
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_observing_and_messaging_do_not_allocate() {
    for mut cfg in [WorldConfig::paper(), WorldConfig::scale()] {
        cfg.comm.dropout = 0.1;
        let mut world = World::new(cfg).unwrap();
        let n = world.num_vehicles();
        let mut rewards = vec![0.0; n];
        let mut obs = vec![0.0; n * world.obs_dim()];
        let actions: Vec<f32> = (0..2 * n).map(|k| (k % 7) as f32 * 0.4).collect();
        let unit: Vec<f32> = (0..3 * n).map(|k| (k % 5) as f32 * 0.4 - 1.0).collect();
        let msgs = vec![0.5; n * 6];
        let mut agg = vec![0.0; n * 6];
        world.reset(1);
        let before = allocations();
        for _ in 0..300 {
            world.aggregate_messages(&msgs, 6, &mut agg).unwrap();
            world.step(&actions, &mut rewards).unwrap();
            world.step_unit(&unit, 3, &mut rewards).unwrap();
            world.observe(&mut obs).unwrap();
        }
        world.reset(2);
        let after = allocations();
        assert_eq!(after - before, 0, "allocations inside the hot path");
    }
}
