//! Node types: the manifest every type declares, and the built-ins of BehaviorTree.CPP 4.10.
//!
//! Each built-in lives with its metadata in one table ([`builtins`]); the TreeNodesModel export
//! and the registry tests read that table.

mod actions;
mod controls;
mod decorators;

use crate::status::NodeStatus;
use crate::tree::{Behavior, NodeKind, PortDecl, TickError};
use crate::value::{PortType, Value};

/// What a builder sees when the tree is created.
#[derive(Debug, Clone, Copy)]
pub struct BuildInfo<'a> {
    /// The node's name.
    pub name: &'a str,
    /// The node's ports ([`BuildInfo::ports`]).
    pub(crate) ports: &'a [crate::tree::Port],
    /// Where their texts are.
    pub(crate) texts: &'a str,
    /// Number of children in the XML.
    pub children: usize,
    /// The factory's script nesting limit ([`crate::xml::Limits::max_script_depth`]).
    pub script_depth: usize,
}

impl BuildInfo<'_> {
    /// Compiles a script within the factory's nesting limit.
    pub fn parse_script(&self, code: &str) -> Result<crate::script::Script, String> {
        crate::script::Script::parse_with_depth(code, self.script_depth).map_err(|e| e.0)
    }

    /// The raw text of a port.
    pub fn raw(&self, name: &str) -> Option<&str> {
        self.ports()
            .find(|(d, _)| d.name == name)
            .map(|(_, raw)| raw)
    }

    /// The node's ports that are set: each one's declaration and raw text (the attribute, or
    /// the declared default).
    pub fn ports(&self) -> impl Iterator<Item = (&PortDecl, &str)> + '_ {
        self.ports.iter().map(|p| (&*p.decl, p.raw(self.texts)))
    }
}

/// Builds a node's behaviour at tree creation; an `Err` fails the creation.
pub type Builder = Box<dyn Fn(&BuildInfo<'_>) -> Result<Box<dyn Behavior>, String> + Send + Sync>;

/// A registered node type.
pub struct NodeManifest {
    /// The XML element name.
    pub id: String,
    /// Structural kind.
    pub kind: NodeKind,
    /// Declared ports.
    pub ports: Vec<PortDecl>,
    /// Builds an instance.
    pub builder: Builder,
}

impl std::fmt::Debug for NodeManifest {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NodeManifest")
            .field("id", &self.id)
            .field("kind", &self.kind)
            .field("ports", &self.ports)
            .finish_non_exhaustive()
    }
}

impl NodeManifest {
    /// A manifest whose builder makes a fresh `B` with `B::default()`.
    pub fn simple<B: Behavior + Default + 'static>(
        id: &str,
        kind: NodeKind,
        ports: Vec<PortDecl>,
    ) -> Self {
        Self {
            id: id.into(),
            kind,
            ports,
            builder: Box::new(|_| Ok(Box::new(B::default()))),
        }
    }
}

/// Every built-in node type except `SubTree` (which the XML layer handles).
pub fn builtins() -> Vec<NodeManifest> {
    let mut v = Vec::new();
    controls::register(&mut v);
    decorators::register(&mut v);
    actions::register(&mut v);
    v
}

/// Reads a status-valued input (`SUCCESS`, `FAILURE`, ...).
pub(crate) fn status_value(v: &Value) -> Option<NodeStatus> {
    match v {
        Value::Str(s) => NodeStatus::parse(s),
        _ => None,
    }
}

pub(crate) fn int_input(ctx: &crate::tree::Ctx<'_>, name: &str) -> Result<i64, TickError> {
    match ctx.require(name)? {
        Value::Int(i) => Ok(i),
        Value::Double(d) => Ok(d as i64),
        Value::Str(s) => Err(ctx.error(&format!("port [{name}]: `{s}` is not a number"))),
    }
}

pub(crate) fn status_input(
    ctx: &crate::tree::Ctx<'_>,
    name: &str,
) -> Result<NodeStatus, TickError> {
    let v = ctx.require(name)?;
    status_value(&v).ok_or_else(|| ctx.error(&format!("port [{name}]: {v:?} is not a status")))
}

pub(crate) fn bool_input(ctx: &crate::tree::Ctx<'_>, name: &str) -> Result<bool, TickError> {
    match ctx.require(name)? {
        Value::Int(i) => Ok(i != 0),
        Value::Double(d) => Ok(d != 0.0),
        Value::Str(s) => crate::value::parse_bool(&s).map_err(|m| ctx.error(&m)),
    }
}

pub(crate) fn port(name: &str, ty: PortType, default: Option<&str>, description: &str) -> PortDecl {
    PortDecl::input(name, ty, default, description)
}
