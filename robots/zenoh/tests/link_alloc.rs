//! The control thread's side of the link does not allocate: reading the latest state,
//! asking its health, writing the command. Counted per thread, so that the subscriber's
//! side (which may allocate) does not count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::Instant;

use sot_zenoh::cdr::{Header, JointState, Message};
use sot_zenoh::link::{CommandSlot, StateInbox, stamp};

struct Counting;

thread_local! {
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

// SAFETY: forwards to the system allocator; the counter is a thread-local Cell.
#[allow(unsafe_code)]
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = COUNT.try_with(|c| c.set(c.get() + 1));
        // SAFETY: same layout, passed on.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: allocated by `alloc` above with this layout.
        unsafe { System.dealloc(p, l) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations() -> u64 {
    COUNT.with(Cell::get)
}

#[test]
fn the_control_side_of_the_link_does_not_allocate() {
    let names: Vec<String> = (1..=7).map(|i| format!("panda_joint{i}")).collect();
    // One instant for every call: the count is of allocations, and the state must stay
    // fresh however long 10,000 debug-build cycles take on a loaded machine.
    let now = Instant::now();
    let inbox = StateInbox::new(&names, 0.02, false, "joint_states");
    let slot = CommandSlot::new(7);
    let msg = JointState {
        header: Header {
            stamp: stamp(1.0),
            frame_id: String::new(),
        },
        name: names.clone(),
        position: vec![0.5; 7],
        ..Default::default()
    }
    .to_cdr();
    inbox.accept(&msg, 1.0, now).unwrap();
    let mut q = [0.0; 7];
    let qd = [0.1; 7];
    // Warm-up (thread-local and arc-swap's per-thread debt slots are set up once).
    inbox.read_q(&mut q);
    let _ = inbox.health(now);
    slot.write(&qd);
    let before = allocations();
    let mut ok = 0;
    for _ in 0..10_000 {
        ok += usize::from(inbox.read_q(&mut q));
        ok += usize::from(inbox.health(now).is_ok());
        slot.write(&qd);
    }
    let during = allocations() - before;
    assert_eq!(ok, 20_000);
    assert_eq!(q, [0.5; 7]);
    assert_eq!(during, 0, "{during} allocations in 10,000 control cycles");
    // The counter counts: one Vec is one allocation.
    let b = allocations();
    let v = std::hint::black_box(vec![1u8; 64]);
    assert_eq!(allocations() - b, 1);
    drop(v);
}
