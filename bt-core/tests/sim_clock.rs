//! A tree given a clock reads it for every deadline: the law is that a timed node completes
//! at the first tick at which its clock has passed the deadline, whatever the wall clock does.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use bt_core::{Clock, Factory, NodeStatus, TickMode, Tree};
use proptest::prelude::*;

struct Sim(AtomicU64);

impl Clock for Sim {
    fn now(&self) -> Duration {
        Duration::from_micros(self.0.load(Ordering::Relaxed))
    }
}

fn tree(body: &str, sim: &Arc<Sim>) -> Tree {
    let mut f = Factory::new();
    f.load_text(&format!(
        r#"<root BTCPP_format="4"><BehaviorTree ID="M">{body}</BehaviorTree></root>"#
    ))
    .unwrap();
    let mut t = f.create_tree(None).unwrap();
    t.set_clock(sim.clone());
    t
}

/// Ticks every `step_us` of simulated time; the simulated time of the first completed tick.
fn completes_at(t: &mut Tree, sim: &Sim, step_us: u64) -> (u64, NodeStatus) {
    let mut now = 0;
    loop {
        sim.0.store(now, Ordering::Relaxed);
        let s = t.tick(TickMode::ExactlyOnce).unwrap();
        if s != NodeStatus::Running {
            return (now, s);
        }
        now += step_us;
        assert!(now < 100_000_000, "never completed");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn sleep_ends_at_the_first_tick_past_its_deadline(msec in 1u64..3000, step in 1u64..50_000) {
        let sim = Arc::new(Sim(AtomicU64::new(0)));
        let mut t = tree(&format!(r#"<Sleep msec="{msec}"/>"#), &sim);
        let (at, s) = completes_at(&mut t, &sim, step);
        prop_assert_eq!(s, NodeStatus::Success);
        prop_assert_eq!(at, (msec * 1000).div_ceil(step) * step);
    }

    #[test]
    fn timeout_fails_at_the_first_tick_past_its_deadline(msec in 1u64..3000, step in 1u64..50_000) {
        let sim = Arc::new(Sim(AtomicU64::new(0)));
        let mut t = tree(
            &format!(r#"<Timeout msec="{msec}"><Sleep msec="100000"/></Timeout>"#),
            &sim,
        );
        let (at, s) = completes_at(&mut t, &sim, step);
        prop_assert_eq!(s, NodeStatus::Failure);
        prop_assert_eq!(at, (msec * 1000).div_ceil(step) * step);
    }
}

#[test]
fn the_wall_clock_does_not_move_a_stopped_simulation() {
    let sim = Arc::new(Sim(AtomicU64::new(0)));
    let mut t = tree(r#"<Delay delay_msec="1"><AlwaysSuccess/></Delay>"#, &sim);
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Running);
    std::thread::sleep(Duration::from_millis(20));
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Running);
    assert_eq!(t.next_deadline(), Some(Duration::from_millis(1)));
    sim.0.store(1000, Ordering::Relaxed);
    assert_eq!(t.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
}
