//! Loading trees: parse (→ [`parse`]), validate and instantiate (→ [`Factory`]), each stage
//! in its own function, every error with its file, line and column.

pub mod parse;

use std::collections::{HashMap, HashSet};

use rustc_hash::FxHashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

use crate::blackboard::{BbId, Blackboards};
use crate::nodes::{BuildInfo, NodeManifest, builtins};
use crate::script::Script;
use crate::status::NodeStatus;
use crate::tree::{
    Behavior, Core, Ctx, Hot, Node, NodeKind, Port, PortDir, TickError, Tree, blackboard_key,
    span_since,
};
use crate::value::{PortType, Value, parse_as};
pub use parse::{Document, El, Element, Pos};

/// An error while loading, validating or instantiating a tree.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct LoadError {
    /// The message, starting with the position when there is one.
    pub message: String,
}

impl LoadError {
    /// An error at `pos`.
    pub fn at(pos: &Pos, msg: impl std::fmt::Display) -> Self {
        Self {
            message: format!("{pos}: {msg}"),
        }
    }
    fn plain(msg: impl Into<String>) -> Self {
        Self {
            message: msg.into(),
        }
    }
}

const PRE: [&str; 4] = ["_failureIf", "_successIf", "_skipIf", "_while"];
const POST: [&str; 4] = ["_onSuccess", "_onFailure", "_post", "_onHalted"];
const IGNORED: [&str; 3] = ["name", "_description", "_uid"];
/// The element names of BehaviorTree.CPP's generic form, `<Action ID="X"/>` for `<X/>`.
const GENERIC: [&str; 4] = ["Action", "Condition", "Control", "Decorator"];

/// Characters BehaviorTree.CPP refuses in model (tree, node type) and port names: they break
/// XML serialisation or file names. Control characters too; non-ASCII is allowed.
fn forbidden_char(name: &str) -> Option<char> {
    // By bytes, through a table: every forbidden character is ASCII, and no byte of a
    // multi-byte character is. Every element's name and attribute names pass here.
    const FORBIDDEN: [bool; 128] = {
        let mut t = [false; 128];
        let mut i = 0;
        while i < 32 {
            t[i] = true;
            i += 1;
        }
        t[127] = true;
        let others = b" <>&\"'/\\:*?|.";
        let mut j = 0;
        while j < others.len() {
            t[others[j] as usize] = true;
            j += 1;
        }
        t
    };
    name.bytes()
        .find(|&c| c < 128 && FORBIDDEN[c as usize])
        .map(char::from)
}

/// BehaviorTree.CPP's `validateModelName`. `pos` is where the name is, asked only for an
/// error (a position clones the file's name).
fn check_model_name(name: &str, pos: impl Fn() -> Pos) -> Result<(), LoadError> {
    if name.is_empty() {
        return Err(LoadError::at(
            &pos(),
            "a model or node type name cannot be empty",
        ));
    }
    if name == "Root" || name == "root" {
        return Err(LoadError::at(
            &pos(),
            "'Root' is a reserved name and cannot be used as a node type or tree ID",
        ));
    }
    if let Some(c) = forbidden_char(name) {
        return Err(LoadError::at(
            &pos(),
            format!("the name '{name}' contains the forbidden character {c:?}"),
        ));
    }
    Ok(())
}

/// Whether an attribute is meant as a port (BehaviorTree.CPP's `IsAllowedPortName`): it starts
/// with a letter, has no forbidden character and is not reserved. Other attributes (`_note`,
/// `_1`) are ignored, as there.
fn is_port_name(name: &str) -> bool {
    name.starts_with(|c: char| c.is_ascii_alphabetic())
        && forbidden_char(name).is_none()
        && name != "name"
        && name != "ID"
}

/// The files of one load: those loaded (a file included twice is loaded once), and the
/// chain of includes being followed (a file in it again is a cycle).
#[derive(Default)]
struct Includes {
    done: HashSet<PathBuf>,
    /// As named: made canonical only when an include is met, so that loading text that
    /// includes nothing asks nothing of the file system.
    chain: Vec<PathBuf>,
}

impl Includes {
    /// If loading `path` now closes a cycle: the chain, `a.xml includes b.xml includes a.xml`.
    fn cycle(&self, path: &Path) -> Option<String> {
        let canon = canonical(path);
        let at = self.chain.iter().position(|c| canonical(c) == canon)?;
        let names: Vec<String> = self.chain[at..]
            .iter()
            .map(|p| canonical(p))
            .chain(std::iter::once(canon))
            .map(|p| p.display().to_string())
            .collect();
        Some(names.join(" includes "))
    }
}

/// The largest tree file read (64 MiB): far beyond any tree written by hand or by Groot2.
pub const TREE_FILE_MAX_BYTES: u64 = 64 << 20;

/// A tree file's bytes, if it is a regular file of at most [`TREE_FILE_MAX_BYTES`]. Checked
/// before opening, since opening a FIFO waits for a writer and `/dev/zero` never ends. (The
/// same rule as sot-core's `files::read`; bt-core depends on nothing of sot-core.)
fn read_tree_file(path: &Path) -> Result<Vec<u8>, String> {
    use std::io::Read as _;
    let meta = std::fs::metadata(path).map_err(|e| e.to_string())?;
    if !meta.is_file() {
        return Err(if meta.is_dir() {
            "not a regular file (a directory)".into()
        } else {
            "not a regular file (a FIFO, a socket or a device)".into()
        });
    }
    if meta.len() > TREE_FILE_MAX_BYTES {
        return Err(format!(
            "{} bytes, more than the {TREE_FILE_MAX_BYTES} allowed",
            meta.len()
        ));
    }
    let mut data = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| f.take(TREE_FILE_MAX_BYTES + 1).read_to_end(&mut data))
        .map_err(|e| e.to_string())?;
    if data.len() as u64 > TREE_FILE_MAX_BYTES {
        return Err(format!("more than the {TREE_FILE_MAX_BYTES} bytes allowed"));
    }
    Ok(data)
}

/// `path` as the same file is named however it is reached (`a/../b.xml`, a symlink).
fn canonical(path: &Path) -> PathBuf {
    path.canonicalize().unwrap_or_else(|_| path.to_owned())
}

struct TreeDef {
    id: String,
    /// The document the tree was written in, shared by the trees it holds.
    doc: Arc<Document>,
    /// The tree's root node: an element of `doc`.
    root: u32,
    /// The manifest of each element of the tree, in document order from `root`
    /// (`u32::MAX` for a SubTree): found once, when the tree was loaded, not at every creation.
    types: Vec<u32>,
}

impl TreeDef {
    fn root(&self) -> El<'_> {
        self.doc.at(self.root)
    }

    /// The manifest of `el`, an element of this tree; `None` for a SubTree.
    fn manifest(&self, el: El<'_>) -> Option<usize> {
        let i = el.index().checked_sub(self.root)?;
        self.types
            .get(i as usize)
            .filter(|&&t| t != u32::MAX)
            .map(|&t| t as usize)
    }
}

/// The node registry and the loaded tree definitions.
///
/// ```
/// use bt_core::{Factory, TickMode, NodeStatus};
/// let mut f = Factory::new();
/// f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="Main">
///     <Sequence><AlwaysSuccess/><Script code="x := 1"/></Sequence>
///   </BehaviorTree></root>"#).unwrap();
/// let mut tree = f.create_tree(None).unwrap();
/// assert_eq!(tree.tick(TickMode::ExactlyOnce).unwrap(), NodeStatus::Success);
/// ```
pub struct Factory {
    manifests: Vec<NodeManifest>,
    /// Each manifest's port declarations, shared by every node of its type (a node's ports
    /// were copies, three allocations a port).
    port_arcs: Vec<Vec<Arc<crate::PortDecl>>>,
    /// Each manifest's ID, shared by every node of its type as its type (and its name, when
    /// it has none of its own).
    id_arcs: Vec<Arc<str>>,
    // FxHash: looked up for every element of every tree created.
    index: FxHashMap<String, usize>,
    trees: Vec<TreeDef>,
    /// Where each tree ID is in `trees`: loading and instantiating stay linear in the number
    /// of definitions (a scan per definition made 40k of them take 24 s).
    tree_index: FxHashMap<String, usize>,
    main_tree: Option<String>,
    /// The one tree of the last main file loaded (not counting the files it includes), when it
    /// has exactly one and names no `main_tree_to_execute`: the tree BehaviorTree.CPP 4.10
    /// creates then (its `detectMainTreeId`).
    main_file_tree: Option<String>,
    /// The ports `<TreeNodesModel>` gives each SubTree ID, with their defaults (`None`: no
    /// default, so the port must be remapped where the SubTree is used).
    subtree_models: HashMap<String, Vec<(String, Option<String>)>>,
    limits: Limits,
}

/// Bounds on what a tree may be, so that no input (a script nested thousands deep, a chain of
/// SubTrees, SubTrees that each use the next one twice) can overflow the stack or exhaust
/// memory: past one, loading or creating the tree is an error naming the file, line and column.
/// The defaults are far beyond any tree written by hand or by Groot2.
///
/// ```
/// let mut f = bt_core::Factory::new();
/// f.set_limits(bt_core::xml::Limits { max_nodes: 2, ..Default::default() });
/// f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="M">
///   <Sequence><AlwaysSuccess/><AlwaysSuccess/></Sequence></BehaviorTree></root>"#).unwrap();
/// let e = f.create_tree(None).err().unwrap();
/// assert!(e.to_string().contains("more than 2 nodes"), "{e}");
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Limits {
    /// Deepest nesting of a script expression ([`MAX_SCRIPT_DEPTH`](crate::script::MAX_SCRIPT_DEPTH)).
    pub max_script_depth: usize,
    /// Most SubTrees nested inside one another (64).
    pub max_subtree_depth: usize,
    /// Deepest nesting of the created tree, counted through its SubTrees (256): ticking and
    /// halting recurse through it.
    pub max_depth: usize,
    /// Most nodes one created tree may have (no bound of its own: [`max_node_bytes`](Self::max_node_bytes)
    /// bounds the tree by its memory instead). `bt-trace run --max-nodes N` and `sotbt run
    /// --max-nodes N` set it.
    pub max_nodes: usize,
    /// Most memory the created tree's nodes may take, bytes (1 GiB): each node counts its
    /// record, its name, path and type, and its ports' texts. BehaviorTree.CPP sets no bound;
    /// this one is there so that a generated tree cannot exhaust memory, not to refuse trees
    /// the reference runs (111,111 nodes take about 40 MB here).
    pub max_node_bytes: usize,
    /// The longest string a script may build or a blackboard entry hold, bytes
    /// ([`MAX_STRING_BYTES`](crate::blackboard::MAX_STRING_BYTES), 1 MiB): past it the node
    /// that tried fails with an error naming it.
    pub max_string_bytes: usize,
}

impl Default for Limits {
    fn default() -> Self {
        Self {
            max_script_depth: crate::script::MAX_SCRIPT_DEPTH,
            max_subtree_depth: 64,
            max_depth: parse::MAX_DEPTH,
            max_nodes: usize::MAX,
            max_node_bytes: 1 << 30,
            max_string_bytes: crate::blackboard::MAX_STRING_BYTES,
        }
    }
}

impl Default for Factory {
    fn default() -> Self {
        Self::new()
    }
}

impl Factory {
    /// A factory with every built-in node type.
    pub fn new() -> Self {
        let mut f = Self {
            manifests: Vec::new(),
            port_arcs: Vec::new(),
            id_arcs: Vec::new(),
            index: FxHashMap::default(),
            trees: Vec::new(),
            tree_index: FxHashMap::default(),
            main_tree: None,
            main_file_tree: None,
            subtree_models: HashMap::new(),
            limits: Limits::default(),
        };
        for m in builtins() {
            f.insert(m);
        }
        f
    }

    fn insert(&mut self, m: NodeManifest) {
        self.index.insert(m.id.clone(), self.manifests.len());
        self.port_arcs
            .push(m.ports.iter().cloned().map(Arc::new).collect());
        self.id_arcs.push(Arc::from(m.id.as_str()));
        self.manifests.push(m);
    }

    /// Registers a node type. Fails if the ID is taken.
    pub fn register(&mut self, m: NodeManifest) -> Result<(), LoadError> {
        if self.index.contains_key(&m.id) || m.id == "SubTree" {
            return Err(LoadError::plain(format!(
                "a node type named [{}] is already registered",
                m.id
            )));
        }
        self.insert(m);
        Ok(())
    }

    /// Whether a node type named `id` is registered (`SubTree` always is).
    pub fn is_registered(&self, id: &str) -> bool {
        self.index.contains_key(id) || id == "SubTree"
    }

    /// The limits trees are loaded and created within.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// Sets the limits for the trees loaded and created from now on.
    pub fn set_limits(&mut self, limits: Limits) {
        self.limits = limits;
    }

    /// The registered node types, in registration order.
    pub fn manifests(&self) -> impl Iterator<Item = &NodeManifest> {
        self.manifests.iter()
    }

    /// IDs of the loaded trees.
    pub fn tree_ids(&self) -> impl Iterator<Item = &str> {
        self.trees.iter().map(|t| t.id.as_str())
    }

    /// Loads a file and, recursively, the files it `<include>`s. Its `main_tree_to_execute`
    /// becomes the default tree.
    pub fn load_file(&mut self, path: &Path) -> Result<(), LoadError> {
        let mut seen = Includes::default();
        self.load_file_inner(path, true, &mut seen)
    }

    fn load_file_inner(
        &mut self,
        path: &Path,
        top: bool,
        seen: &mut Includes,
    ) -> Result<(), LoadError> {
        let canon = canonical(path);
        // Included twice along different paths (a diamond): its trees are already loaded.
        if !seen.done.insert(canon) {
            return Ok(());
        }
        let bytes = read_tree_file(path)
            .map_err(|e| LoadError::plain(format!("{}: cannot read: {e}", path.display())))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            LoadError::plain(format!(
                "{}: not valid UTF-8 (byte {})",
                path.display(),
                e.utf8_error().valid_up_to()
            ))
        })?;
        self.load_doc(Document::parse_owned(text, path)?, path, top, seen)
    }

    fn load_doc(
        &mut self,
        doc: Document,
        path: &Path,
        top: bool,
        seen: &mut Includes,
    ) -> Result<(), LoadError> {
        let dir = path.parent().map(Path::to_owned).unwrap_or_default();
        seen.chain.push(path.to_owned());
        let r = self.load_root(Arc::new(doc), top, Some(&dir), seen);
        seen.chain.pop();
        r
    }

    /// Loads XML text as if it were the file `path`: errors name `path`, and includes are
    /// resolved against its folder.
    pub fn load_text_at(&mut self, text: &str, path: &Path) -> Result<(), LoadError> {
        let mut seen = Includes::default();
        self.load_doc(Document::parse(text, path)?, path, true, &mut seen)
    }

    /// Loads XML text (includes are resolved against the working directory).
    pub fn load_text(&mut self, text: &str) -> Result<(), LoadError> {
        let doc = Document::parse(text, Path::new(""))?;
        let mut seen = Includes::default();
        self.load_root(Arc::new(doc), true, None, &mut seen)
    }

    /// The SubTree entries of a `<TreeNodesModel>`: their ports and defaults, which apply
    /// where the SubTree is used (BehaviorTree.CPP 4.10's `loadSubtreeModel`).
    fn load_subtree_models(&mut self, models: El<'_>) -> Result<(), LoadError> {
        for sub in models.children().filter(|c| c.tag() == "SubTree") {
            let Some(id) = sub.attr("ID") else {
                return Err(LoadError::at(
                    &sub.pos(),
                    "Missing attribute 'ID' in SubTree element within TreeNodesModel",
                ));
            };
            let ports = self.subtree_models.entry(id.to_owned()).or_default();
            for p in sub
                .children()
                .filter(|p| matches!(p.tag(), "input_port" | "output_port" | "inout_port"))
            {
                let Some(name) = p.attr("name") else {
                    return Err(LoadError::at(
                        &p.pos(),
                        "Missing attribute [name] in port (SubTree model)",
                    ));
                };
                // An empty default is none, as BehaviorTree.CPP reads it.
                let default = p
                    .attr("default")
                    .filter(|d| !d.is_empty())
                    .map(str::to_owned);
                match ports.iter_mut().find(|(n, _)| n == name) {
                    Some(existing) => existing.1 = default,
                    None => ports.push((name.to_owned(), default)),
                }
            }
        }
        Ok(())
    }

    fn load_root(
        &mut self,
        doc: Arc<Document>,
        top: bool,
        dir: Option<&Path>,
        seen: &mut Includes,
    ) -> Result<(), LoadError> {
        let root = doc.root();
        if root.tag() != "root" {
            return Err(LoadError::at(
                &root.pos(),
                format!("the root element must be <root>, found <{}>", root.tag()),
            ));
        }
        if top && let Some(main) = root.attr("main_tree_to_execute") {
            self.main_tree = Some(main.to_owned());
        }
        let own_trees: Vec<String> = root
            .children()
            .filter(|c| c.tag() == "BehaviorTree")
            .map(|c| c.attr("ID").unwrap_or("BehaviorTree_0").to_owned())
            .collect();
        if top {
            self.main_file_tree = match own_trees.as_slice() {
                [one] => Some(one.clone()),
                _ => None,
            };
        }
        let mut models = 0;
        for child in root.children() {
            match child.tag() {
                "include" => {
                    let Some(p) = child.attr("path") else {
                        return Err(LoadError::at(&child.pos(), "<include> needs a `path`"));
                    };
                    let full = dir.map_or_else(|| PathBuf::from(p), |d| d.join(p));
                    if let Some(chain) = seen.cycle(&full) {
                        // BehaviorTree.CPP 4.10 follows it until its stack overflows.
                        return Err(LoadError::at(
                            &child.pos(),
                            format!("an include cycle: {chain}"),
                        ));
                    }
                    self.load_file_inner(&full, false, seen)?;
                }
                "BehaviorTree" => {
                    if let Some(id) = child.attr("ID") {
                        check_model_name(id, || child.pos())?;
                        if self.index.contains_key(id) || id == "SubTree" {
                            return Err(LoadError::at(
                                &child.pos(),
                                format!("the tree ID [{id}] is the name of a registered node type"),
                            ));
                        }
                    }
                    let id = child.attr("ID").unwrap_or("BehaviorTree_0").to_owned();
                    if child.child_count() != 1 {
                        return Err(LoadError::at(
                            &child.pos(),
                            format!(
                                "<BehaviorTree ID=\"{id}\"> must have exactly one root node, found {}",
                                child.child_count()
                            ),
                        ));
                    }
                    let Some(tree_root) = child.children().next() else {
                        unreachable!("checked: exactly one child")
                    };
                    let mut seen = Seen {
                        types: Vec::with_capacity(tree_root.subtree_len()),
                        tags: [None; 8],
                        next: 0,
                    };
                    self.validate(tree_root, &mut seen)?;
                    let types = seen.types;
                    // A second tree with the same ID replaces the first, as in BehaviorTree.CPP
                    // (and goes last, as before: the order is the one `tree_ids` reports).
                    if let Some(old) = self.tree_index.remove(&id) {
                        self.trees.remove(old);
                        for (i, t) in self.trees.iter().enumerate().skip(old) {
                            self.tree_index.insert(t.id.clone(), i);
                        }
                    }
                    self.tree_index.insert(id.clone(), self.trees.len());
                    self.trees.push(TreeDef {
                        id,
                        doc: Arc::clone(&doc),
                        root: tree_root.index(),
                        types,
                    });
                }
                "TreeNodesModel" => {
                    models += 1;
                    if models > 1 {
                        return Err(LoadError::at(
                            &child.pos(),
                            "only one <TreeNodesModel> is supported",
                        ));
                    }
                    self.load_subtree_models(child)?;
                }
                other => {
                    return Err(LoadError::at(
                        &child.pos(),
                        format!("unexpected element <{other}> inside <root>"),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Checks a tree's node elements against the registry, `root` first and then the rest in
    /// document order (so the first error is the one a depth-first walk meets first);
    /// `seen.types` gets each element's manifest in that order (`u32::MAX` for a SubTree).
    /// No recursion: nesting is bounded by the parser's [`parse::MAX_DEPTH`] already.
    fn validate<'d>(&self, root: El<'d>, seen: &mut Seen<'d>) -> Result<(), LoadError> {
        for el in root.subtree() {
            self.validate_one(el, seen)?;
        }
        Ok(())
    }

    /// Checks one node element, not its children.
    fn validate_one<'d>(&self, el: El<'d>, seen: &mut Seen<'d>) -> Result<(), LoadError> {
        // Scripts are attributes with a leading `_`; most elements have none.
        if el.has_underscored() {
            for (k, v) in el.attrs() {
                if PRE.iter().chain(POST.iter()).any(|p| *p == k) {
                    Script::parse_with_depth(v, self.limits.max_script_depth).map_err(|e| {
                        LoadError::at(&el.pos(), format!("script in `{k}` of <{}>: {e}", el.tag()))
                    })?;
                }
            }
        }
        if el.tag() == "SubTree" {
            seen.types.push(u32::MAX);
            let Some(id) = el.attr("ID") else {
                return Err(LoadError::at(&el.pos(), "<SubTree> needs an `ID`"));
            };
            if el.child_count() != 0 {
                return Err(LoadError::at(&el.pos(), "<SubTree> must not have children"));
            }
            check_model_name(id, || el.pos())?;
            if self.index.contains_key(id) {
                return Err(LoadError::at(
                    &el.pos(),
                    format!("<SubTree ID=\"{id}\">: the ID is the name of a registered node type"),
                ));
            }
            if let Some(v) = el.attr("_autoremap") {
                crate::value::parse_bool(v).map_err(|e| {
                    LoadError::at(&el.pos(), format!("<SubTree ID=\"{id}\">: _autoremap: {e}"))
                })?;
            }
            return Ok(());
        }
        let unknown =
            |type_name: &str| LoadError::at(&el.pos(), format!("unknown node type [{type_name}]"));
        let (type_name, mi) = if GENERIC.contains(&el.tag()) {
            let id = el.attr("ID").ok_or_else(|| {
                LoadError::at(
                    &el.pos(),
                    format!("the element <{}> must have the attribute [ID]", el.tag()),
                )
            })?;
            (id, *self.index.get(id).ok_or_else(|| unknown(id))?)
        } else {
            let tag = el.tag();
            let known = seen.tags.iter().flatten().find(|(t, _)| *t == tag);
            let mi = match known {
                Some(&(_, mi)) => Some(mi as usize),
                None => {
                    check_model_name(tag, || el.pos())?;
                    self.index.get(tag).copied()
                }
            };
            if el.has_id() {
                return Err(LoadError::at(
                    &el.pos(),
                    format!("the attribute [ID] is not allowed in <{tag}>"),
                ));
            }
            let mi = mi.ok_or_else(|| unknown(tag))?;
            if known.is_none() {
                seen.remember(tag, mi);
            }
            (tag, mi)
        };
        // Manifests are only added: the index stays valid.
        seen.types.push(mi as u32);
        let m = &self.manifests[mi];
        let n = el.child_count();
        match m.kind {
            NodeKind::Control if n == 0 => {
                return Err(LoadError::at(
                    &el.pos(),
                    format!("the control node <{}> needs at least one child", el.tag()),
                ));
            }
            NodeKind::Decorator if n != 1 => {
                return Err(LoadError::at(
                    &el.pos(),
                    format!(
                        "the decorator <{}> needs exactly one child, found {n}",
                        el.tag()
                    ),
                ));
            }
            NodeKind::Action | NodeKind::Condition if n != 0 => {
                return Err(LoadError::at(
                    &el.pos(),
                    format!("the leaf node <{}> must not have children", el.tag()),
                ));
            }
            _ => {}
        }
        let control = m.kind == NodeKind::Control;
        if control && type_name == "TryCatch" && n < 2 {
            return Err(LoadError::at(
                &el.pos(),
                "TryCatch needs at least 2 children (the tries and the catch)",
            ));
        }
        if control && type_name == "ReactiveSequence" {
            // As BehaviorTree.CPP checks it: children are looked up by element name (so the
            // generic form is unknown here), and only these names count as asynchronous.
            const ASYNC: [&str; 4] = [
                "ThreadedAction",
                "StatefulActionNode",
                "CoroActionNode",
                "AsyncSequence",
            ];
            let mut asynchronous = 0;
            for c in el.children() {
                let kind = match self.index.get(c.tag()) {
                    Some(&i) => Some(self.manifests[i].kind),
                    None if c.tag() == "SubTree" => None,
                    None => {
                        return Err(LoadError::at(
                            &c.pos(),
                            format!("unknown node type [{}] in a ReactiveSequence", c.tag()),
                        ));
                    }
                };
                if kind == Some(NodeKind::Control) && ASYNC.contains(&c.tag()) {
                    asynchronous += 1;
                    if asynchronous > 1 {
                        return Err(LoadError::at(
                            &el.pos(),
                            "a ReactiveSequence cannot have more than one asynchronous child",
                        ));
                    }
                }
            }
        }
        for (k, _) in el.attrs() {
            let known =
                !is_port_name(k) || IGNORED.contains(&k) || m.ports.iter().any(|p| p.name == k);
            if !known {
                return Err(LoadError::at(
                    &el.pos(),
                    format!(
                        "a port with name [{k}] is found in the XML (<{}>, line {}) but not in \
                         the providedPorts() of its registered node type.",
                        el.tag(),
                        el.pos().line
                    ),
                ));
            }
        }
        Ok(())
    }

    /// Instantiates a tree: `id`, else `main_tree_to_execute`, else the only tree loaded, else
    /// the main file's only tree (the files it includes may add others).
    pub fn create_tree(&self, id: Option<&str>) -> Result<Tree, LoadError> {
        let id = match (id, &self.main_tree) {
            (Some(id), _) => id.to_owned(),
            (None, Some(m)) => m.clone(),
            (None, None) if self.trees.len() == 1 => self.trees[0].id.clone(),
            // Included files added trees; the main file's own one is the tree to create.
            (None, None) if let Some(own) = &self.main_file_tree => own.clone(),
            (None, None) => {
                return Err(LoadError::plain(format!(
                    "{} trees are loaded and none is marked main_tree_to_execute; say which to create",
                    self.trees.len()
                )));
            }
        };
        let def = self
            .tree_index
            .get(&id)
            .and_then(|&i| self.trees.get(i))
            .ok_or_else(|| LoadError::plain(format!("no tree with ID [{id}] is loaded")))?;
        // At least the root tree's nodes; SubTrees add theirs.
        let size = def.root().subtree_len();
        let mut b = Build {
            factory: self,
            nodes: Vec::with_capacity(size),
            hot: Vec::with_capacity(size),
            names: Vec::new(),
            type_names: vec![u32::MAX; self.manifests.len()],
            // Reserved for the root tree's nodes: a path is about 20 bytes, and about one node
            // in two has a port.
            paths: String::with_capacity(24 * size),
            kids: Vec::with_capacity(size),
            scratch: Vec::new(),
            ports: Vec::with_capacity(size / 2),
            texts: String::with_capacity(4 * size),
            bbs: {
                let mut bbs = Blackboards::default();
                bbs.set_max_string_bytes(self.limits.max_string_bytes);
                bbs
            },
            stack: Vec::new(),
            depth: 0,
            subtree_paths: rustc_hash::FxHashSet::default(),
            node_bytes: 0,
        };
        let bb = b.bbs.add(&id, None, false);
        b.stack.push(id.clone());
        b.node(def, def.root(), bb, "")?;
        Ok(Tree {
            core: Core {
                nodes: b.nodes,
                hot: b.hot,
                names: b.names,
                kids: b.kids,
                paths: b.paths,
                ports: b.ports,
                texts: b.texts,
                bbs: crate::blackboard::SharedBlackboards::new(b.bbs),
                wake_up: false,
                observers: Vec::new(),
                timers: Vec::new(),
                clock: Arc::new(crate::tree::WallClock::new()),
                hooks: None,
                instrumented: false,
                start: Duration::ZERO,
            },
            root: 0,
        })
    }
}

/// What validating a tree found: each element's manifest, in document order (`u32::MAX` for a
/// SubTree), and the manifests of the last few tags met, so that a tag written hundreds of
/// times is checked and looked up once rather than at every element.
struct Seen<'d> {
    types: Vec<u32>,
    tags: [Option<(&'d str, u32)>; 8],
    /// The entry of `tags` to replace next.
    next: usize,
}

impl<'d> Seen<'d> {
    fn remember(&mut self, tag: &'d str, manifest: usize) {
        // Fewer manifests than a u32 counts (each is a registration).
        self.tags[self.next] = Some((tag, manifest as u32));
        self.next = (self.next + 1) % self.tags.len();
    }
}

struct Build<'f> {
    factory: &'f Factory,
    nodes: Vec<Node>,
    /// The tick's records of the nodes, beside `nodes`.
    hot: Vec<Hot>,
    /// The nodes' names and types ([`Node::name`]), and where each manifest's ID is in it
    /// (`u32::MAX`: not yet).
    names: Vec<Arc<str>>,
    type_names: Vec<u32>,
    /// The nodes' paths, one after the other ([`Node::path`]).
    paths: String,
    /// The nodes' children, node after node.
    kids: Vec<u32>,
    /// The children of the nodes being built, innermost last.
    scratch: Vec<u32>,
    /// The nodes' ports, and their texts.
    ports: Vec<Port>,
    texts: String,
    bbs: Blackboards,
    stack: Vec<String>,
    /// Nesting of the node being built, through SubTrees.
    depth: usize,
    /// The paths of the SubTrees made so far: two with one path (the same `name` under one
    /// parent) are an error, as in BehaviorTree.CPP 4.10 (Groot2 could not tell them apart).
    subtree_paths: rustc_hash::FxHashSet<String>,
    /// What the nodes made so far take, bytes (as [`Limits::max_node_bytes`] counts them).
    node_bytes: usize,
}

fn scripts(
    el: El<'_>,
    names: &[&str; 4],
    max_depth: usize,
) -> Result<[Option<Arc<Script>>; 4], LoadError> {
    let mut out: [Option<Arc<Script>>; 4] = Default::default();
    for (i, n) in names.iter().enumerate() {
        if let Some(src) = el.attr(n) {
            out[i] = Some(Arc::new(
                Script::parse_with_depth(src, max_depth)
                    .map_err(|e| LoadError::at(&el.pos(), e))?,
            ));
        }
    }
    Ok(out)
}

impl<'f> Build<'f> {
    /// Adds a name to the tree's names; its index.
    fn add_name(&mut self, name: Arc<str>) -> u32 {
        self.names.push(name);
        // Fewer names than nodes, whose count is a u32.
        (self.names.len() - 1) as u32
    }

    fn node(
        &mut self,
        def: &'f TreeDef,
        el: El<'f>,
        bb: BbId,
        prefix: &str,
    ) -> Result<usize, LoadError> {
        self.depth += 1;
        let r = self.node_inner(def, el, bb, prefix);
        self.depth -= 1;
        r
    }

    fn node_inner(
        &mut self,
        def: &'f TreeDef,
        el: El<'f>,
        bb: BbId,
        prefix: &str,
    ) -> Result<usize, LoadError> {
        let limits = self.factory.limits;
        if self.nodes.len() >= limits.max_nodes {
            return Err(LoadError::at(
                &el.pos(),
                format!(
                    "the tree would have more than {} nodes (Factory::set_limits raises the limit; --max-nodes on the command line)",
                    limits.max_nodes
                ),
            ));
        }
        // The node's record, its strings (name, path and type, about three times the element's
        // attribute text at most) and its ports' texts.
        self.node_bytes += std::mem::size_of::<Node>()
            + 3 * el.attr_bytes()
            + el.attr_count() * std::mem::size_of::<Port>()
            + prefix.len()
            + 2 * el.name().len();
        if self.node_bytes > limits.max_node_bytes {
            return Err(LoadError::at(
                &el.pos(),
                format!(
                    "the tree's nodes would take more than {} MiB (after {} nodes; Factory::set_limits raises the limit)",
                    limits.max_node_bytes >> 20,
                    self.nodes.len()
                ),
            ));
        }
        if self.depth > limits.max_depth {
            return Err(LoadError::at(
                &el.pos(),
                format!(
                    "the tree, with its SubTrees, nests deeper than {} levels (through {})",
                    limits.max_depth,
                    self.stack.join(" → ")
                ),
            ));
        }
        let idx = self.nodes.len();
        let uid = u32::try_from(idx + 1)
            .map_err(|_| LoadError::at(&el.pos(), "the tree has too many nodes"))?;
        let manifest = def.manifest(el);
        let type_id = match manifest {
            Some(mi) => match self.type_names.get(mi).copied().filter(|&t| t != u32::MAX) {
                Some(t) => t,
                None => {
                    let t = self.add_name(Arc::clone(&self.factory.id_arcs[mi]));
                    if let Some(slot) = self.type_names.get_mut(mi) {
                        *slot = t;
                    }
                    t
                }
            },
            None => self.add_name(Arc::from(el.attr("ID").unwrap_or("SubTree"))),
        };
        let name = match el.name_attr() {
            Some(n) if n != &*self.names[type_id as usize] => self.add_name(Arc::from(n)),
            _ => type_id,
        };
        // `prefix` `name` [`::` uid], written without `format!`: this runs for every node.
        let start = self.paths.len();
        self.paths.push_str(prefix);
        self.paths.push_str(&self.names[name as usize]);
        // The same index exactly when the element has no `name` of its own (or the type's).
        if name == type_id {
            self.paths.push_str("::");
            push_u32(&mut self.paths, uid);
        }
        let path = span_since(&self.paths, start)
            .ok_or_else(|| LoadError::at(&el.pos(), "the tree's paths exceed 4 GiB"))?;
        let kind = manifest.map_or(NodeKind::SubTree, |mi| self.factory.manifests[mi].kind);
        // Pre and post scripts are attributes with a leading `_`; most elements have none.
        let scripts = if el.has_underscored() {
            let both = [
                scripts(el, &PRE, limits.max_script_depth)?,
                scripts(el, &POST, limits.max_script_depth)?,
            ];
            both.iter()
                .flatten()
                .any(Option::is_some)
                .then(|| Box::new(both))
        } else {
            None
        };
        let scripted = scripts.is_some();
        self.nodes.push(Node {
            uid,
            path,
            name,
            type_id,
            kind,
            bb,
            scripts,
        });
        let mut flags = 0;
        if scripted {
            flags |= crate::tree::SCRIPTED;
        }
        if matches!(kind, NodeKind::Decorator | NodeKind::SubTree) {
            flags |= crate::tree::RESETS_CHILD;
        }
        self.hot.push(Hot {
            behavior: None,
            first: 0,
            count: 0,
            ports: 0,
            n_ports: 0,
            status: NodeStatus::Idle,
            flags,
        });
        let Some(mi) = manifest else {
            let id = Arc::clone(&self.names[type_id as usize]);
            self.subtree(el, idx, bb, prefix, &id)?;
            return Ok(idx);
        };
        let m = &self.factory.manifests[mi];
        let decls = &self.factory.port_arcs[mi];
        let first_port = self.ports.len();
        for decl in decls {
            let raw = match (el.attr(&decl.name), &decl.default) {
                (Some(v), _) => v,
                (None, Some(d)) => d.as_str(),
                (None, None) => continue,
            };
            let key_span = crate::tree::key_span(raw);
            if let Some(key) = key_span.and_then(|k| k.resolve(&decl.name, raw)) {
                self.bbs
                    .create_for_port(bb, key, decl.ty)
                    .map_err(|e| LoadError::at(&el.pos(), e))?;
            } else if decl.dir != PortDir::Output
                && !matches!(
                    decl.ty,
                    PortType::Any | PortType::AnyValue | PortType::String
                )
                && let Err(e) = parse_as(decl.ty, raw)
            {
                return Err(LoadError::at(
                    &el.pos(),
                    format!("port [{}] of <{}>: {e}", decl.name, el.name()),
                ));
            }
            let at = self.texts.len();
            self.texts.push_str(raw);
            let span = span_since(&self.texts, at)
                .ok_or_else(|| LoadError::at(&el.pos(), "the tree's port texts exceed 4 GiB"))?;
            self.ports.push(Port {
                decl: Arc::clone(decl),
                key: key_span,
                raw: span,
                cache: Default::default(),
                seen: Default::default(),
                value: Default::default(),
                // Blackboards are fewer than nodes, whose count is a u32.
                bb: bb as u32,
            });
        }
        // The ports of all nodes so far are fewer than their attributes and defaults, counted
        // in bytes against a u32 above; a node type's own are its manifest's.
        let n_ports = u16::try_from(self.ports.len() - first_port).map_err(|_| {
            LoadError::at(
                &el.pos(),
                format!("<{}> has more than 65535 ports", el.name()),
            )
        })?;
        let mark = self.scratch.len();
        for c in el.children() {
            let child = self.node(def, c, bb, prefix)?;
            // Below the uid limit, a u32.
            self.scratch.push(child as u32);
        }
        let first = self.kids.len() as u32;
        self.kids.extend_from_slice(&self.scratch[mark..]);
        self.scratch.truncate(mark);
        let count = self.kids.len() as u32 - first;
        let info = BuildInfo {
            name: &self.names[self.nodes[idx].name as usize],
            ports: &self.ports[first_port..],
            texts: &self.texts,
            children: count as usize,
            script_depth: limits.max_script_depth,
        };
        let behavior = (m.builder)(&info)
            .map_err(|e| LoadError::at(&el.pos(), format!("<{}>: {e}", el.name())))?;
        let h = &mut self.hot[idx];
        (h.behavior, h.first, h.count) = (Some(behavior), first, count);
        (h.ports, h.n_ports) = (first_port as u32, n_ports);
        Ok(idx)
    }

    fn subtree(
        &mut self,
        el: El<'_>,
        idx: usize,
        bb: BbId,
        prefix: &str,
        id: &str,
    ) -> Result<(), LoadError> {
        if self.stack.len() > self.factory.limits.max_subtree_depth {
            return Err(LoadError::at(
                &el.pos(),
                format!(
                    "SubTrees nest deeper than {} levels (Factory::set_limits raises the limit)",
                    self.factory.limits.max_subtree_depth
                ),
            ));
        }
        if self.stack.iter().any(|s| s == id) {
            return Err(LoadError::at(
                &el.pos(),
                format!(
                    "the SubTree [{id}] includes itself (a cycle through {})",
                    self.stack.join(" → ")
                ),
            ));
        }
        let def = self
            .factory
            .tree_index
            .get(id)
            .and_then(|&i| self.factory.trees.get(i))
            .ok_or_else(|| LoadError::at(&el.pos(), format!("no tree with ID [{id}] is loaded")))?;
        let instance = match el.attr("name") {
            Some(n) => format!("{prefix}{n}"),
            None => format!("{prefix}{id}::{}", self.nodes[idx].uid),
        };
        if !self.subtree_paths.insert(instance.clone()) {
            return Err(LoadError::at(
                &el.pos(),
                format!(
                    "Duplicate SubTree path detected: '{instance}': two SubTrees with the same `name` under one parent; give them different names, or none (a path is then made from the ID)"
                ),
            ));
        }
        let autoremap = el
            .attr("_autoremap")
            .map(crate::value::parse_bool)
            .transpose()
            .map_err(|e| LoadError::at(&el.pos(), format!("_autoremap: {e}")))?
            .unwrap_or(false);
        let child_bb = self.bbs.add(&instance, Some(bb), autoremap);
        let mut remapping: Vec<(&str, &str)> = el
            .attrs()
            .filter(|(k, _)| !(*k == "ID" || *k == "name" || k.starts_with('_')))
            .collect();
        // The SubTree's model: a port the XML does not remap takes its default, and one with
        // no default must be remapped (unless the SubTree remaps everything by itself).
        if !autoremap && let Some(model) = self.factory.subtree_models.get(id) {
            for (port, default) in model {
                if remapping.iter().any(|(k, _)| k == port) {
                    continue;
                }
                match default {
                    Some(d) => remapping.push((port, d)),
                    None => {
                        return Err(LoadError::at(
                            &el.pos(),
                            format!(
                                "In the <TreeNodesModel> the <Subtree ID=\"{id}\"> is defining a mandatory port called [{port}], but you are not remapping it"
                            ),
                        ));
                    }
                }
            }
        }
        for (k, v) in remapping {
            match blackboard_key(k, v) {
                Some(ext) => self.bbs.add_remap(child_bb, k, ext),
                None => self
                    .bbs
                    .set_own(child_bb, k, literal_value(v))
                    .map_err(|e| LoadError::at(&el.pos(), e))?,
            }
        }
        self.stack.push(id.to_owned());
        let child = self.node(def, def.root(), child_bb, &format!("{instance}/"))?;
        self.stack.pop();
        let behavior: Box<dyn Behavior> = Box::new(SubTreeNode);
        let h = &mut self.hot[idx];
        (h.behavior, h.first, h.count) = (Some(behavior), self.kids.len() as u32, 1);
        // Below the uid limit, a u32.
        self.kids.push(child as u32);
        Ok(())
    }
}

/// Appends `n` in decimal.
fn push_u32(s: &mut String, mut n: u32) {
    let mut buf = [0u8; 10];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    s.extend(buf[i..].iter().map(|&d| char::from(d)));
}

/// A literal SubTree port value: a complete integer or number is stored as one, anything else
/// as a string, as BehaviorTree.CPP 4.10 does with `std::from_chars`: an integer has no `.`,
/// `e` or `E`; neither may start with `+` or a space (`+3` stays the string `"+3"`).
fn literal_value(v: &str) -> Value {
    let str_value = || Value::Str(v.to_owned());
    if v.starts_with(|c: char| c == '+' || c.is_whitespace()) {
        return str_value();
    }
    if !v.contains(['.', 'e', 'E'])
        && let Ok(i) = v.parse::<i64>()
    {
        return Value::Int(i);
    }
    // Rust's parse takes what from_chars takes here (digits, a sign, `.`, an exponent, and
    // `inf`/`nan`), after the `+` and space excluded above.
    match v.parse::<f64>() {
        Ok(d) => Value::Double(d),
        Err(_) => str_value(),
    }
}

/// `SubTree`: runs the referenced tree's root; a completed child is reset.
struct SubTreeNode;

impl Behavior for SubTreeNode {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        if ctx.status() == NodeStatus::Idle {
            ctx.set_status(NodeStatus::Running);
        }
        let st = ctx.tick_child(0)?;
        if st.is_completed() {
            ctx.reset_children()?;
        }
        Ok(st)
    }
}
