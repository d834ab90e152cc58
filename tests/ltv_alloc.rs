//! The LTV `do_step` contract "no allocation": counted with a counting global
//! allocator (this test binary only).
//!
//! The counter is per thread (a `const` thread-local `Cell`, no destructor,
//! as in `fmi_no_alloc.rs`): the test harness's own threads may allocate
//! while the test runs (a busy machine made a process-wide counter see 4).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use flexplant::plant::{NoLog, PlantModel};

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn do_step_does_not_allocate() {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/ltv_oscillator/scene.toml");
    let scene = flexplant::scene::Scene::load(&path).unwrap();
    let model = flexplant::ltv::LtvModel::from_scene(&scene).unwrap();
    let l = model.layout();
    for rho in [1.0, 0.5] {
        let mut values = model.start_values();
        values[l.rho_inf] = rho;
        let mut inst = model.instantiate();
        inst.initialize(0.0, &mut values).unwrap();
        let before = allocations();
        for i in 0..200 {
            values[l.u] = (i as f64 * 0.1).sin();
            inst.do_step(i as f64 * 0.05, 0.05, &mut values, &mut NoLog)
                .unwrap();
        }
        let after = allocations();
        assert_eq!(
            after - before,
            0,
            "do_step allocated {} times",
            after - before
        );
    }
}
