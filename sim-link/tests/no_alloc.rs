//! The lockstep loop does not allocate: a flight twice as long makes exactly as many heap
//! allocations (everything is reserved before the loop starts).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

use ground::scenario::Scenario;
use sim_link::lockstep::{FlightConfig, fly_paper};
use sim_link::profile::Profile;

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

// SAFETY: forwards every call to the system allocator unchanged; only counts. Counting
// allocations needs a global allocator, and implementing one is unsafe by definition.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as ours.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(Cell::get) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as ours.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_for(duration_s: f64, profile: Profile, record: bool) -> u64 {
    let mut scenario = Scenario::load("paper-18").expect("built-in");
    scenario.duration_s = duration_s;
    let cfg = FlightConfig::paper(scenario, profile, 1, record);
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    let result = fly_paper(&cfg);
    COUNTING.with(|c| c.set(false));
    assert!(!result.metrics.crashed);
    ALLOCATIONS.load(Ordering::Relaxed)
}

#[test]
fn allocation_count_does_not_grow_with_flight_length() {
    for profile in [Profile::IDEAL, Profile::LAB, Profile::HARSH] {
        for record in [false, true] {
            let short = allocations_for(15.0, profile, record);
            let long = allocations_for(30.0, profile, record);
            assert_eq!(
                short, long,
                "{} record={record}: {short} vs {long} allocations",
                profile.name
            );
            assert!(short > 0, "the counter counts");
        }
    }
}
