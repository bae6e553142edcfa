//! bt-core on its own (`cargo run -p bt-only`): the dependency tree has no linear algebra and
//! no robot. A door-opening tree as it would be written for BehaviorTree.CPP, with three user
//! nodes: a condition closure, a synchronous action closure, and a stateful action that takes
//! several ticks.

use bt_core::api::StatefulAction;
use bt_core::{Ctx, Factory, NodeStatus, PortDecl, PortType, TickError, TickMode, Value};

const TREE: &str = r#"
<root BTCPP_format="4" main_tree_to_execute="Door">
  <BehaviorTree ID="Door">
    <Sequence>
      <Fallback>
        <IsDoorOpen/>
        <RetryUntilSuccessful num_attempts="3">
          <OpenDoor effort="{effort}"/>
        </RetryUntilSuccessful>
      </Fallback>
      <WalkThrough steps="4"/>
      <Script code="done := true"/>
    </Sequence>
  </BehaviorTree>
</root>"#;

/// Walks `steps` steps, one per tick.
#[derive(Default)]
struct WalkThrough {
    left: i64,
}

impl StatefulAction for WalkThrough {
    fn on_start(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        self.left = ctx.get::<i64>("steps")?.unwrap_or(1);
        Ok(NodeStatus::Running)
    }
    fn on_running(&mut self, _ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        self.left -= 1;
        println!("  step, {} to go", self.left);
        Ok(if self.left > 0 {
            NodeStatus::Running
        } else {
            NodeStatus::Success
        })
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut factory = Factory::new();
    factory.register_simple_condition("IsDoorOpen", vec![], |ctx| {
        let (bb, id) = ctx.blackboard();
        Ok(matches!(bb.get_as::<bool>(id, "door_open"), Ok(Some(true))))
    })?;
    factory.register_simple_action(
        "OpenDoor",
        vec![PortDecl::input(
            "effort",
            PortType::Double,
            None,
            "push (N)",
        )],
        |ctx| {
            // The door gives way on the second push: ports read the blackboard each tick.
            let effort = ctx.get::<f64>("effort")?.unwrap_or(0.0);
            println!("  push with {effort} N");
            ctx.bb_set("effort", Value::Double(effort + 20.0))?;
            if effort >= 20.0 {
                ctx.bb_set("door_open", Value::Int(1))?;
                Ok(NodeStatus::Success)
            } else {
                Ok(NodeStatus::Failure)
            }
        },
    )?;
    factory.register_stateful_action::<WalkThrough>(
        "WalkThrough",
        vec![PortDecl::input(
            "steps",
            PortType::Int,
            Some("1"),
            "steps to walk",
        )],
    )?;
    factory.load_text(TREE)?;
    let mut tree = factory.create_tree(None)?;
    tree.blackboards().set(0, "effort", Value::Double(10.0))?;
    bt_core::log::attach_stdout_logger(&mut tree);

    let mut ticks = 0;
    let status = loop {
        ticks += 1;
        let s = tree.tick(TickMode::ExactlyOnce)?;
        if s != NodeStatus::Running || ticks == 50 {
            break s;
        }
    };
    let done = tree.blackboards().get_as::<bool>(0, "done");
    println!("{status} after {ticks} ticks, done = {done:?}");
    if status == NodeStatus::Success && done == Ok(Some(true)) {
        Ok(())
    } else {
        Err(format!("the tree ended {status}").into())
    }
}
