//! A recorded Groot2 session: the replies of BehaviorTree.CPP 4.10.0's own `Groot2Publisher`
//! to a scripted client (`examples/groot2_session.rs`: the tree, statuses, blackboards,
//! breakpoints reached, unlocked and removed, replacements, recording, and 30-odd bad
//! requests) are in `tests/recorded/groot2/session.txt`; bt-core's publisher must give the
//! same transcript (feature `groot2`).
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

#[path = "../examples/groot2_session.rs"]
mod session;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use bt_core::groot2::Groot2Publisher;
use bt_core::{Factory, TickMode};

#[test]
fn a_scripted_session_gets_the_replies_behaviortree_cpp_gave() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/recorded/groot2");
    let expected = std::fs::read_to_string(dir.join("session.txt")).unwrap();
    let mut f = Factory::new();
    // The tracer's nodes are in the reference's model list too.
    bt_core::trace::register_test_nodes(&mut f);
    f.load_file(&dir.join("session.xml")).unwrap();
    let mut tree = f.create_tree(None).unwrap();
    let publisher = (0..20)
        .find_map(|_| {
            let port = std::net::TcpListener::bind("127.0.0.1:0")
                .ok()?
                .local_addr()
                .ok()?
                .port();
            if port == u16::MAX {
                return None;
            }
            Groot2Publisher::attach_on(&mut tree, &f, "127.0.0.1", port).ok()
        })
        .expect("no free port pair");
    let port = publisher.port();
    // Ticked as the reference's tracer ticked it (`--sleep-ms 5 --keep-going`): the tree
    // starts again each time it ends, and waits at its breakpoints.
    let stop = Arc::new(AtomicBool::new(false));
    let ticking = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            while !stop.load(Ordering::Relaxed) {
                tree.tick(TickMode::ExactlyOnce).unwrap();
                std::thread::sleep(Duration::from_millis(5));
                tree.poll_timers().unwrap();
            }
            tree
        })
    };
    let got = session::Session::connect(port).play();
    stop.store(true, Ordering::Relaxed);
    // Dropping the publisher releases a breakpoint the tree might be waiting at.
    drop(publisher);
    ticking.join().unwrap();
    let (want, have): (Vec<&str>, Vec<&str>) = (expected.lines().collect(), got.lines().collect());
    for (i, (w, h)) in want.iter().zip(&have).enumerate() {
        assert_eq!(w, h, "line {} of the transcript differs", i + 1);
    }
    assert_eq!(want.len(), have.len(), "transcript length\n{got}");
}
