//! A port remembers where its blackboard entry was found (an epoch-checked slot), and the
//! value it read while no lock that could write was taken. The law: whatever entries are
//! created, written and removed in between, from the tree, from outside it, or from another
//! thread, a port read through that memory gives what a fresh lookup gives.
#![allow(clippy::unwrap_used)] // a failed unwrap is a failed test

use std::sync::{Arc, Mutex};

use bt_core::{
    Behavior, Ctx, Factory, NodeKind, NodeManifest, NodeStatus, PortDecl, PortType, TickError,
    TickMode, Value,
};
use proptest::prelude::*;

/// What one probe saw: (cached, fresh) for the entry its `key` names, then for its `value`.
type Seen = Vec<[(Option<Value>, Option<Value>); 2]>;

struct Probe(Arc<Mutex<Seen>>);

impl Behavior for Probe {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        let named = ctx.named_entry("key")?;
        let input = ctx.input("value")?;
        let (fresh_named, fresh_input) = {
            // A read lock: the ports' remembered values stay valid, so the next reads use them.
            let (bbs, bb) = ctx.read_blackboard();
            let name = ctx.raw_port("key").unwrap();
            let key = ctx.port_key("value").unwrap();
            (
                bbs.get(bb, name).and_then(|e| e.value.clone()),
                bbs.get(bb, &key).and_then(|e| e.value.clone()),
            )
        };
        self.0
            .lock()
            .unwrap()
            .push([(named, fresh_named), (input, fresh_input)]);
        Ok(NodeStatus::Success)
    }
}

const TREES: &str = r#"<root BTCPP_format="4" main_tree_to_execute="Main">
  <BehaviorTree ID="Main">
    <Sequence>
      <Probe key="a" value="{a}"/>
      <Probe key="b" value="{c}"/>
      <SubTree ID="Sub" _autoremap="true"/>
      <SubTree ID="Sub2" y="{b}"/>
      <Script code="c := 5"/>
      <Probe key="c" value="{b}"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub">
    <Sequence>
      <Probe key="a" value="{b}"/>
      <UnsetBlackboard key="c"/>
      <Probe key="c" value="{c}"/>
    </Sequence>
  </BehaviorTree>
  <BehaviorTree ID="Sub2"><Probe key="y" value="{y}"/></BehaviorTree>
</root>"#;

#[derive(Debug, Clone)]
enum Op {
    Set(usize, &'static str, i64),
    Unset(usize, &'static str),
    /// A write from another thread, through the shared handle.
    SetElsewhere(usize, &'static str, i64),
    /// A read from outside, which changes nothing.
    Read(usize, &'static str),
    Tick,
}

fn op() -> impl Strategy<Value = Op> {
    let key = prop_oneof![Just("a"), Just("b"), Just("c"), Just("y")];
    // Boards in creation order: 0 Main, 1 Sub, 2 Sub2.
    prop_oneof![
        (0usize..3, key.clone(), -2i64..3).prop_map(|(b, k, v)| Op::Set(b, k, v)),
        (0usize..3, key.clone()).prop_map(|(b, k)| Op::Unset(b, k)),
        (0usize..3, key.clone(), -2i64..3).prop_map(|(b, k, v)| Op::SetElsewhere(b, k, v)),
        (0usize..3, key).prop_map(|(b, k)| Op::Read(b, k)),
        Just(Op::Tick),
        Just(Op::Tick),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn a_remembered_entry_is_the_entry_a_fresh_lookup_finds(ops in prop::collection::vec(op(), 1..40)) {
        let seen = Arc::new(Mutex::new(Seen::new()));
        let mut f = Factory::new();
        let s = seen.clone();
        f.register(NodeManifest {
            id: "Probe".into(),
            kind: NodeKind::Action,
            ports: vec![
                PortDecl::input("key", PortType::String, None, "an entry's name"),
                PortDecl::input("value", PortType::Any, None, "an entry"),
            ],
            builder: Box::new(move |_| Ok(Box::new(Probe(s.clone())))),
        })
        .unwrap();
        f.load_text(TREES).unwrap();
        let mut tree = f.create_tree(None).unwrap();
        let mut ticks = 0;
        for op in ops {
            match op {
                Op::Set(b, k, v) => {
                    // A write the entry's type refuses changes nothing, which is fine here.
                    let _ = tree.blackboards().set(b, k, Value::Int(v));
                }
                Op::Unset(b, k) => tree.blackboards().unset(b, k),
                Op::SetElsewhere(b, k, v) => {
                    let shared = tree.shared_blackboards();
                    std::thread::spawn(move || {
                        let _ = shared.lock().set(b, k, Value::Int(v));
                    })
                    .join()
                    .unwrap();
                }
                Op::Read(b, k) => {
                    let _ = tree.read_blackboards().get(b, k).cloned();
                }
                Op::Tick => {
                    tree.tick(TickMode::ExactlyOnce).unwrap();
                    ticks += 1;
                }
            }
        }
        let seen = seen.lock().unwrap();
        prop_assert_eq!(seen.len(), 6 * ticks);
        for (i, pair) in seen.iter().enumerate() {
            for (what, (cached, fresh)) in ["key", "value"].iter().zip(pair) {
                prop_assert_eq!(cached, fresh, "read {} of probe {}", what, i % 6);
            }
        }
    }
}
