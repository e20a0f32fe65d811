//! The IK solves must not touch the heap (docs/design.md §2.6): a counting allocator checks it.
// A global allocator needs `unsafe impl`; it only forwards to the system allocator.
#![allow(unsafe_code, clippy::unwrap_used)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicUsize, Ordering};

use pneumarm::JointVec;
use pneumarm::ik::adaptive::{AdaptiveOptions, solve_adaptive};
use pneumarm::ik::path::PathSolver;
use pneumarm::ik::{Method, Options, solve};
use pneumarm::kinematics::Chain;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

thread_local! {
    // Only the measuring thread counts: the test harness's own threads (output capture, the
    // "running for over 60 s" notice on a loaded machine) allocate at any time.
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.try_with(Cell::get).unwrap_or(false) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocations_during(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    COUNTING.with(|c| c.set(true));
    f();
    COUNTING.with(|c| c.set(false));
    ALLOCATIONS.load(Ordering::Relaxed) - before
}

#[test]
fn solves_do_not_allocate() {
    // One test function: the counter is global and the test harness runs tests on threads.
    let chain = Chain::new(&[0.1; 6], 0.0).unwrap();
    let qmax = [30f64.to_radians(); 6];
    let targets: Vec<[f64; 2]> = (0..50)
        .map(|k| {
            let p = chain.forward(&[0.3 * (k as f64 * 0.37).sin(), -0.2, 0.1, 0.2, -0.1, 0.05]);
            [p.x, p.y]
        })
        .collect();
    let barrier = Options::default();
    let unweighted = Options {
        method: Method::Unweighted,
        ..Options::default()
    };
    let mut results = Vec::with_capacity(200);
    let n = allocations_during(|| {
        for t in &targets {
            results.push(solve(&chain, &qmax, *t, &[0.0; 6], &barrier).is_ok());
            results.push(solve(&chain, &qmax, *t, &[0.0; 6], &unweighted).is_ok());
        }
        // Unreachable: the closest-point search runs too.
        results.push(solve(&chain, &qmax, [2.0, 0.0], &[0.0; 6], &barrier).is_ok());
        let mut path = PathSolver::new(&chain, &qmax, &[0.0; 6], &barrier);
        for t in &targets {
            results.push(path.next_point(*t).attempt.error.is_none());
        }
        let lf = |q: &[f64]| -> Option<JointVec> {
            Some(q.iter().map(|v| 0.55 - 0.3 * v.abs()).collect())
        };
        for t in &targets[..10] {
            results.push(solve_adaptive(&chain, &lf, *t, &AdaptiveOptions::default()).is_ok());
        }
    });
    assert_eq!(n, 0, "heap allocations during the solves");
    assert!(results.iter().filter(|ok| **ok).count() >= 150);
}
