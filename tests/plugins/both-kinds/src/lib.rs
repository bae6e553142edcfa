//! Test fixture: a task type (`CountedPosture`, a posture task that counts how often it was
//! built) and a node type (`PostureBuilt`, SUCCESS when the count has reached `at_least`) in
//! one library. The node sees the task's count only if the host loaded one copy of the
//! library for both declarations. `Panics` (an action) panics when ticked, and `BadBuilder`
//! when built, as does the task type `PanicTask`: hosts must turn these into errors.

use std::sync::atomic::{AtomicUsize, Ordering};

use bt_core::plugin::NodeRegistrar;
use bt_core::{PortDecl, PortType};
use sot_core::TaskKind;
use sot_core::plugin::PluginRegistrar;
use sot_core::registry::{TaskTypeDecl, builder};

static BUILT: AtomicUsize = AtomicUsize::new(0);

fn tasks(r: &mut PluginRegistrar) {
    r.add_task_type(TaskTypeDecl {
        name: "PanicTask",
        kind: TaskKind::Motion,
        default_priority: 2,
        default_gain: 1.0,
        params: vec![],
        build: builder(|_, _, _| panic!("a plugin task builder's bug")),
    });
    r.add_task_type(TaskTypeDecl {
        name: "CountedPosture",
        kind: TaskKind::Motion,
        default_priority: 2,
        default_gain: 1.0,
        params: vec![],
        build: builder(|_, robot, gain| {
            BUILT.fetch_add(1, Ordering::SeqCst);
            let q: Vec<f64> = robot
                .limits()
                .q_min
                .iter()
                .zip(&robot.limits().q_max)
                .map(|(a, b)| 0.5 * (a + b))
                .collect();
            Ok(Box::new(sot_core::tasks::Posture::new(q, gain)?))
        }),
    });
}

fn nodes(r: &mut NodeRegistrar) {
    r.add_simple_condition(
        "PostureBuilt",
        vec![PortDecl::input(
            "at_least",
            PortType::Int,
            Some("1"),
            "builds",
        )],
        |ctx| {
            let n: i64 = ctx.get("at_least")?.unwrap_or(1);
            Ok(BUILT.load(Ordering::SeqCst) as i64 >= n)
        },
    );
    r.add_simple_action("Panics", vec![], |_| panic!("a plugin node's bug"));
    r.add(bt_core::NodeManifest {
        id: "BadBuilder".into(),
        kind: bt_core::NodeKind::Action,
        ports: vec![],
        builder: Box::new(|_| panic!("a plugin builder's bug")),
    });
}

sot_core::export_plugin!(tasks);
bt_core::export_bt_plugin!(nodes);
