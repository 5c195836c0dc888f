//! The step pipeline allocates nothing per time step: once its scratch has grown to the pair list,
//! a step that does not rebuild the neighbour list makes no heap allocation, on one thread and on
//! two. (A rebuild allocates the new list; `mindlin-deresiewicz` allocates a contact's field when
//! the contact forms, not per step; this test uses `hertz-mindlin`, whose histories are fixed.)

use conbal_core::control::{Component, ControlSpec};
use conbal_core::law::{hertz_mindlin, LawSpec};
use conbal_core::material::Material;
use conbal_core::math::Dim;
use conbal_core::packing::{generate, PackingSpec};
use conbal_core::state::{Dynamics, TimeStep, World};
use conbal_core::step::Pipeline;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Counts every allocation and reallocation of the process.
struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: as above.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: as above.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// A 3D packing of 600 spheres under an isotropic servo to 100 kPa.
fn world() -> World {
    let spec = PackingSpec {
        dim: Dim::Three,
        count: 600,
        radii: vec![0.5e-3, 0.75e-3],
        fractions: vec![0.5, 0.5],
        grading: None,
        initial_porosity: 0.7,
        seed: 9,
        thickness: None,
    };
    let (cell, parts) = generate(&spec).unwrap();
    let m = Material::GLASS_BEADS;
    let dynamics = Dynamics {
        rotation: true,
        local_damping: 0.7,
        density_scaling: 1.0,
        time_step: TimeStep::Stiffness(0.5),
        skin: 0.05e-3,
        retune_every: 100,
    };
    let law = LawSpec::Spring(hertz_mindlin(&m, 0.32, 0.0));
    let mut w = World::new(cell, parts, m, law, dynamics);
    let mut c = ControlSpec::fixed();
    for i in 0..3 {
        c.components[i] = Component::Stress(100e3);
    }
    c.gain = 0.05;
    c.max_rate = 20.0;
    w.control = c;
    w
}

#[test]
fn steps_without_a_rebuild_do_not_allocate() {
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut w = world();
            let mut pipe = Pipeline::new();
            // Compaction until the packing carries load: contacts form, the list is rebuilt, the
            // scratch grows.
            while w.measures.contacts < 900 && w.step < 200_000 {
                pipe.step(&mut w).unwrap();
            }
            let (mut quiet, mut allocating, mut retunes) = (0, Vec::new(), 0);
            for _ in 0..1500 {
                let rebuilds = w.nb.rebuilds;
                let retune = w.step.is_multiple_of(w.params.dynamics.retune_every);
                let before = ALLOCATIONS.load(Ordering::Relaxed);
                pipe.step(&mut w).unwrap();
                let n = ALLOCATIONS.load(Ordering::Relaxed) - before;
                if w.nb.rebuilds == rebuilds {
                    quiet += 1;
                    retunes += retune as usize;
                    if n > 0 {
                        allocating.push((w.step, n));
                    }
                }
            }
            assert!(w.measures.contacts >= 900, "a packed state");
            assert!(
                quiet > 500,
                "{threads} threads: {quiet} steps without a rebuild"
            );
            assert!(retunes > 2, "re-estimates of the time step among them");
            assert!(
                allocating.is_empty(),
                "{threads} threads: steps that allocated (step, allocations): {allocating:?}"
            );
        });
    }
}
