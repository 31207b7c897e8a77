//! The servo path allocates nothing: a counting global allocator watches whole session ticks
//! (read → law update → plant integration) of every built-in scenario, and single law steps.
//!
//! Only allocations made by the counting thread itself are counted (a thread-local switch), so
//! the test harness's own threads cannot disturb the count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use teleop_server::serve::{MasterInput, RemoteSession, WatchdogConfig};
use teleop_server::sim::{scenario, Scenario, Session};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.load(Ordering::SeqCst))
}

#[test]
fn session_ticks_allocate_nothing() {
    // The counter itself works: one Vec is one allocation.
    let (v, n) = count(|| std::hint::black_box(vec![1u8; 10]));
    assert_eq!((v.len(), n), (10, 1), "the counting allocator missed an allocation");

    for (name, text) in scenario::BUILTIN {
        let mut sc = Scenario::from_toml(text).unwrap();
        // Contacts exercise the environment's loop too.
        sc.environment.contacts.push(teleop_plants::environment::Contact::Disc {
            centre: [0.5, -0.2],
            radius: 0.05,
            stiffness: 2000.0,
            damping: 20.0,
        });
        let mut session = Session::new(&sc).unwrap();
        // Warm up outside the counted region (first-touch paths, lazy statics).
        for _ in 0..10 {
            session.tick().unwrap();
        }
        let (ok, allocs) = count(|| (0..5000).all(|_| session.tick().is_ok()));
        assert!(ok, "{name}: the session stopped while counting");
        assert_eq!(allocs, 0, "{name}: {allocs} heap allocations in 5000 ticks");
    }
}

/// The remote-master session (what the networked servo loop steps): normal ticks, held
/// samples, the safe state and re-synchronisation allocate nothing either.
#[test]
fn remote_session_ticks_allocate_nothing() {
    let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    let x0 = nalgebra::Vector2::new(0.5781, -0.1324);
    let sample = |k: u64| MasterInput {
        seq: k,
        x: x0 + nalgebra::Vector2::new(0.0, 1e-5 * k as f64),
        xd: nalgebra::Vector2::new(0.0, 0.01),
        f_h: nalgebra::Vector2::zeros(),
    };
    for k in 0..10 {
        remote.tick(Some(sample(k))).unwrap();
    }
    let (ok, allocs) = count(|| {
        (10..3000u64).all(|k| {
            let input = (!(1000..1500).contains(&k) && k % 7 != 0).then(|| sample(k));
            remote.tick(input).is_ok()
        })
    });
    assert!(ok, "the remote session stopped while counting");
    assert!(remote.stats.watchdog_trips == 1 && remote.stats.held > 500, "{:?}", remote.stats);
    assert_eq!(allocs, 0, "{allocs} heap allocations in the remote session");
}
