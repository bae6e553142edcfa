//! # bt-core
//!
//! A BehaviorTree.CPP v4-compatible behaviour-tree engine with no robotics dependency: load the
//! XML trees you already have, register your own nodes, tick.
//!
//! ```
//! use bt_core::{Factory, NodeStatus, TickMode};
//! let mut factory = Factory::new();
//! factory.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="Main">
//!     <Sequence><Script code="n := 1"/><ScriptCondition code="n == 1"/></Sequence>
//!   </BehaviorTree></root>"#)?;
//! let mut tree = factory.create_tree(None)?;
//! assert_eq!(tree.tick(TickMode::ExactlyOnce)?, NodeStatus::Success);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
//!
//! **Status:** the engine, the scripting language, the blackboard and the built-in nodes are
//! in place and checked against the BehaviorTree.CPP 4.10 conformance cases; the stdout and `.btlog`
//! loggers ([`log`]) and the TreeNodesModel export ([`Factory::tree_nodes_model`]) too.

pub mod api;
pub mod blackboard;
#[cfg(feature = "groot2")]
pub mod groot2;
pub mod log;
pub mod nodes;
#[cfg(feature = "plugins")]
pub mod plugin;
pub mod script;
mod status;
pub mod trace;
pub mod tree;
pub mod value;
pub mod xml;

pub use blackboard::{BbId, Blackboards, Entry};
pub use blackboard::{ReadGuard, SharedBlackboards};
pub use nodes::{BuildInfo, NodeManifest};
pub use status::NodeStatus;
pub use tree::{
    Behavior, Clock, Ctx, Event, NodeInfo, NodeKind, PortDecl, PortDir, TickError, TickMode, Tree,
    WallClock,
};
pub use value::{PortType, Value};
pub use xml::{Factory, Limits, LoadError};
