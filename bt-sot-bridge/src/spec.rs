//! What a node asks the controller for: a task type from the registry
//! ([`sot_core::registry`]) with parameter values and a gain.
//!
//! Naming: for a task type `T`, the Non-Blocking node is `<T>` and the Blocking node is
//! `<TBlocking>` (for example `<Plane>` and `<PositionBlocking>`). Every node has the ports of
//! its type's parameters plus `priority` and `gain` (defaults per type); Blocking nodes add
//! `threshold` (on ‖e‖) and `timeout` (seconds). Vector parameters are written `"x;y;z"` or
//! point to the blackboard (`target="{goal}"`), in which case a changed entry updates the
//! active task in place.

use sot_core::registry::{ParamValue, Params, Registry, TaskBuilder, TaskTypeDecl, named};
use sot_core::{RobotModel, Task, TaskError};

/// A task as the BT set it: its type, parameter values and gain.
#[derive(Clone)]
pub struct TaskSpec {
    /// The task type's name.
    pub type_name: &'static str,
    /// Parameter values, defaults filled in.
    pub params: Params,
    /// Gain.
    pub gain: f64,
    build: TaskBuilder,
}

impl PartialEq for TaskSpec {
    fn eq(&self, other: &Self) -> bool {
        // Builders are identified by their type's name.
        self.type_name == other.type_name && self.params == other.params && self.gain == other.gain
    }
}

impl std::fmt::Debug for TaskSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TaskSpec")
            .field("type_name", &self.type_name)
            .field("params", &self.params)
            .field("gain", &self.gain)
            .finish()
    }
}

impl TaskSpec {
    /// A spec of type `decl`; missing parameters take the type's defaults.
    pub fn new(decl: &TaskTypeDecl, params: Params, gain: f64) -> Result<Self, TaskError> {
        Ok(Self {
            type_name: decl.name,
            params: params.with_defaults(decl)?,
            gain,
            build: decl.build.clone(),
        })
    }

    /// A spec from parameter texts, as written in XML: `TaskSpec::parse(&reg, "Plane",
    /// &[("normal", "0;0;1"), ("offset", "0.05")], None)`. `gain` defaults to the type's.
    pub fn parse(
        registry: &Registry,
        type_name: &str,
        params: &[(&str, &str)],
        gain: Option<f64>,
    ) -> Result<Self, String> {
        let decl = registry
            .task_type(type_name)
            .ok_or_else(|| format!("unknown task type `{type_name}`"))?;
        let mut p = Params::default();
        for (name, text) in params {
            let d = decl
                .params
                .iter()
                .find(|d| d.name == *name)
                .ok_or_else(|| format!("task type `{type_name}` has no parameter `{name}`"))?;
            p.set(
                name,
                ParamValue::parse(d.ty, text).map_err(|e| format!("`{name}`: {e}"))?,
            );
        }
        Self::new(decl, p, gain.unwrap_or(decl.default_gain)).map_err(|e| e.to_string())
    }

    /// The task-type name.
    pub fn type_name(&self) -> &'static str {
        self.type_name
    }

    /// Builds the sot-core task for `robot`, reporting `name`.
    pub fn build(&self, robot: &dyn RobotModel, name: &str) -> Result<Box<dyn Task>, TaskError> {
        Ok(named((self.build)(&self.params, robot, self.gain)?, name))
    }
}
