//! The plugin's node types, linked (`register_on`): the laws their docs state.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use bt_core::{Factory, NodeStatus, TickMode, Value};
use proptest::prelude::*;

fn factory() -> Factory {
    let mut f = Factory::new();
    bt_node_plugin::register_on(&mut f).unwrap();
    f
}

fn run(xml: &str, max_ticks: usize) -> (Vec<NodeStatus>, bt_core::Tree) {
    let mut f = factory();
    f.load_text(xml).unwrap();
    let mut tree = f.create_tree(None).unwrap();
    let mut out = Vec::new();
    for _ in 0..max_ticks {
        let s = tree.tick(TickMode::ExactlyOnce).unwrap();
        out.push(s);
        if s != NodeStatus::Running {
            break;
        }
    }
    (out, tree)
}

proptest! {
    /// `CountTo n` is RUNNING for n − 1 ticks and SUCCESS on the n-th (on the first when
    /// n ≤ 1), with the count written each tick.
    #[test]
    fn count_to_succeeds_on_the_nth_tick(n in 0i64..20) {
        let xml = format!(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
            <CountTo n="{n}" count="{{c}}"/></BehaviorTree></root>"#);
        let (statuses, tree) = run(&xml, 50);
        let ticks = n.max(1) as usize;
        prop_assert_eq!(statuses.len(), ticks);
        prop_assert_eq!(*statuses.last().unwrap(), NodeStatus::Success);
        let c = tree.blackboards().get(0, "c").unwrap().value.clone().unwrap();
        prop_assert_eq!(c, Value::Int(ticks as i64));
    }

    /// `RoundRobin` over k children that each succeed at once ends on the k-th tick, and
    /// fails on the tick its first failing child gets.
    #[test]
    fn round_robin_gives_each_child_one_tick(k in 1usize..8, fail_at in proptest::option::of(0usize..8)) {
        let fail_at = fail_at.filter(|i| *i < k);
        let children: String = (0..k)
            .map(|i| if Some(i) == fail_at { "<AlwaysFailure/>" } else { "<AlwaysSuccess/>" })
            .collect();
        let xml = format!(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
            <RoundRobin>{children}</RoundRobin></BehaviorTree></root>"#);
        let (statuses, _) = run(&xml, 50);
        match fail_at {
            Some(i) => {
                prop_assert_eq!(statuses.len(), i + 1);
                prop_assert_eq!(*statuses.last().unwrap(), NodeStatus::Failure);
            }
            None => {
                prop_assert_eq!(statuses.len(), k);
                prop_assert_eq!(*statuses.last().unwrap(), NodeStatus::Success);
            }
        }
    }

    /// `Negate` is an involution: two of them give the child's own status.
    #[test]
    fn negate_twice_is_the_child(ok in any::<bool>()) {
        let child = if ok { "AlwaysSuccess" } else { "AlwaysFailure" };
        let xml = format!(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
            <Negate><Negate><{child}/></Negate></Negate></BehaviorTree></root>"#);
        let (statuses, _) = run(&xml, 1);
        prop_assert_eq!(statuses[0], if ok { NodeStatus::Success } else { NodeStatus::Failure });
    }

    /// `IsMultipleOf` agrees with `%`.
    #[test]
    fn is_multiple_of_is_the_remainder(value in -1000i64..1000, of in 1i64..50) {
        let xml = format!(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
            <IsMultipleOf value="{value}" of="{of}"/></BehaviorTree></root>"#);
        let (statuses, _) = run(&xml, 1);
        let want = if value % of == 0 { NodeStatus::Success } else { NodeStatus::Failure };
        prop_assert_eq!(statuses[0], want);
    }
}

/// Halting `CountTo` starts its count again: a halted count is not resumed.
#[test]
fn a_halted_count_starts_again() {
    let mut f = factory();
    f.load_text(
        r#"<root BTCPP_format="4"><BehaviorTree ID="M">
            <CountTo n="3" count="{c}"/></BehaviorTree></root>"#,
    )
    .unwrap();
    let mut tree = f.create_tree(None).unwrap();
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Running
    );
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Running
    );
    tree.halt_tree().unwrap();
    assert_eq!(
        tree.tick(TickMode::ExactlyOnce).unwrap(),
        NodeStatus::Running
    );
    let c = tree
        .blackboards()
        .get(0, "c")
        .unwrap()
        .value
        .clone()
        .unwrap();
    assert_eq!(c, Value::Int(1));
}

/// Bad port values are tick errors naming the port, not panics.
#[test]
fn bad_ports_are_errors_naming_them() {
    for (xml, port) in [
        (r#"<IsMultipleOf value="4" of="0"/>"#, "[of]"),
        (r#"<CountTo n="-1"/>"#, "[n]"),
    ] {
        let mut f = factory();
        f.load_text(&format!(
            r#"<root BTCPP_format="4"><BehaviorTree ID="M">{xml}</BehaviorTree></root>"#
        ))
        .unwrap();
        let mut tree = f.create_tree(None).unwrap();
        let e = tree.tick(TickMode::ExactlyOnce).unwrap_err().to_string();
        assert!(e.contains(port), "{e}");
    }
}
