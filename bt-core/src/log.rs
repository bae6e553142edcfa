//! Loggers built on the status-change observer ([`Tree::observe`]): a stdout logger and a
//! `.btlog` writer in BehaviorTree.CPP's FileLogger2 format, which Groot2 replays.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::sync::{Arc, Mutex, PoisonError};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::NodeStatus;
use crate::tree::{Event, NodeKind, PortDir, Tree};
use crate::xml::Factory;

/// Prints every status change to stdout as `[elapsed s] path: PREV -> NEW` (elapsed on the
/// tree's [`Clock`](crate::tree::Clock)).
///
/// ```
/// # let mut f = bt_core::Factory::new();
/// # f.load_text(r#"<root BTCPP_format="4"><BehaviorTree ID="M"><AlwaysSuccess/></BehaviorTree></root>"#).unwrap();
/// # let mut tree = f.create_tree(None).unwrap();
/// bt_core::log::attach_stdout_logger(&mut tree);
/// ```
pub fn attach_stdout_logger(tree: &mut Tree) {
    let clock = tree.clock();
    let start = clock.now();
    tree.observe(move |ev| {
        if let Event::Status {
            path, prev, status, ..
        } = ev
        {
            println!(
                "[{:.3}]: {path:<25} {prev} -> {status}",
                clock.now().saturating_sub(start).as_secs_f64()
            );
        }
    });
}

fn xml_escape(out: &mut String, s: &str) {
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            c => out.push(c),
        }
    }
}

fn kind_tag(kind: NodeKind) -> &'static str {
    match kind {
        NodeKind::Control => "Control",
        NodeKind::Decorator => "Decorator",
        NodeKind::Action => "Action",
        NodeKind::Condition => "Condition",
        NodeKind::SubTree => "SubTree",
    }
}

impl Factory {
    /// The `<TreeNodesModel>` element for every registered node type, sorted by ID, so that
    /// Groot2 can edit trees that use them.
    pub fn tree_nodes_model(&self) -> String {
        // SubTree is no registered type here, but BehaviorTree.CPP lists it with its port.
        let subtree = crate::NodeManifest {
            id: "SubTree".into(),
            kind: NodeKind::SubTree,
            ports: vec![crate::PortDecl::input(
                "_autoremap",
                crate::PortType::Bool,
                Some("false"),
                "remap every port to the entry of the same name",
            )],
            builder: Box::new(|_| Err("SubTree is created by the loader".into())),
        };
        let mut ms: Vec<_> = self.manifests().chain(std::iter::once(&subtree)).collect();
        ms.sort_by(|a, b| a.id.cmp(&b.id));
        let mut out = String::from("    <TreeNodesModel>\n");
        for m in ms {
            let tag = kind_tag(m.kind);
            let _ = write!(out, "        <{tag} ID=\"");
            xml_escape(&mut out, &m.id);
            if m.ports.is_empty() {
                out.push_str("\"/>\n");
                continue;
            }
            out.push_str("\">\n");
            for p in &m.ports {
                let ptag = match p.dir {
                    PortDir::Input => "input_port",
                    PortDir::Output => "output_port",
                    PortDir::InOut => "inout_port",
                };
                let _ = write!(out, "            <{ptag} name=\"");
                xml_escape(&mut out, &p.name);
                let _ = write!(out, "\" type=\"{}\"", p.ty.name());
                if let Some(d) = &p.default {
                    out.push_str(" default=\"");
                    xml_escape(&mut out, d);
                    out.push('"');
                }
                if p.description.is_empty() {
                    out.push_str("/>\n");
                } else {
                    out.push('>');
                    xml_escape(&mut out, &p.description);
                    let _ = writeln!(out, "</{ptag}>");
                }
            }
            let _ = writeln!(out, "        </{tag}>");
        }
        out.push_str("    </TreeNodesModel>\n");
        out
    }

    /// A whole document holding only the TreeNodesModel (what `bt-trace models` prints).
    pub fn tree_nodes_model_document(&self) -> String {
        format!(
            "<root BTCPP_format=\"4\">\n{}</root>\n",
            self.tree_nodes_model()
        )
    }
}

impl Tree {
    /// The instantiated tree as XML, one `<BehaviorTree>` per tree instance in the order they
    /// were created, every node with its `name` (a SubTree with its `_fullpath` instead), its
    /// ports and `_uid`: BehaviorTree.CPP's `WriteTreeToXML` with metadata, the header Groot2
    /// expects in a `.btlog` and in its tree reply.
    pub fn instance_xml(&self) -> String {
        let mut out = String::new();
        let bbs = self.core.bbs.read();
        let mut instances = vec![(self.root, String::new(), bbs.name(0).to_owned())];
        // A SubTree's instance is created when the SubTree node is: in uid order.
        let core = &self.core;
        let mut subtrees: Vec<usize> = (0..core.nodes.len())
            .filter(|&i| core.nodes[i].kind == NodeKind::SubTree && !core.children(i).is_empty())
            .collect();
        subtrees.sort_by_key(|&i| core.nodes[i].uid);
        for i in subtrees {
            let child = core.children(i)[0] as usize;
            let instance = bbs.name(core.nodes[child].bb).to_owned();
            instances.push((child, instance, core.type_id(i).to_owned()));
        }
        drop(bbs);
        for (root, fullpath, id) in &instances {
            out.push_str("    <BehaviorTree ID=\"");
            xml_escape(&mut out, id);
            out.push_str("\" _fullpath=\"");
            xml_escape(&mut out, fullpath);
            out.push_str("\">\n");
            self.node_xml(*root, 2, &mut out);
            out.push_str("    </BehaviorTree>\n");
        }
        out
    }

    fn node_xml(&self, idx: usize, depth: usize, out: &mut String) {
        let n = &self.core.nodes[idx];
        let indent = "    ".repeat(depth);
        let tag = if n.kind == NodeKind::SubTree {
            "SubTree"
        } else {
            self.core.type_id(idx)
        };
        let _ = write!(out, "{indent}<{tag}");
        if n.kind == NodeKind::SubTree {
            out.push_str(" ID=\"");
            xml_escape(out, self.core.type_id(idx));
            out.push_str("\" _fullpath=\"");
            if let Some(&child) = self.core.children(idx).first() {
                let bbs = self.core.bbs.read();
                xml_escape(out, bbs.name(self.core.nodes[child as usize].bb));
            }
        } else {
            out.push_str(" name=\"");
            xml_escape(out, self.core.name(idx));
        }
        let _ = write!(out, "\" _uid=\"{}\"", n.uid);
        for p in self.core.ports(idx) {
            let _ = write!(out, " {}=\"", p.decl.name);
            xml_escape(out, p.raw(&self.core.texts));
            out.push('"');
        }
        let children = self.core.children(idx);
        if n.kind == NodeKind::SubTree || children.is_empty() {
            out.push_str("/>\n");
            return;
        }
        out.push_str(">\n");
        for &c in children {
            self.node_xml(c as usize, depth + 1, out);
        }
        let _ = writeln!(out, "{indent}</{tag}>");
    }
}

/// BehaviorTree.CPP's numbering of statuses on the wire (.btlog records, Groot2).
pub(crate) fn status_byte(s: NodeStatus) -> u8 {
    match s {
        NodeStatus::Idle => 0,
        NodeStatus::Running => 1,
        NodeStatus::Success => 2,
        NodeStatus::Failure => 3,
        NodeStatus::Skipped => 4,
    }
}

/// A `.btlog` being written, as BehaviorTree.CPP's FileLogger2 writes it: the header at once,
/// then the records, written out at least every [`FLUSH_PERIOD`] by a thread of the logger's
/// own (never by the thread that ticks), so that a process killed at any moment leaves a valid,
/// truncated log that Groot2 opens. [`flush`](Self::flush) writes them out now.
#[derive(Clone)]
pub struct FileLogger2 {
    inner: Arc<Mutex<BufWriter<File>>>,
}

/// How often a [`FileLogger2`]'s records reach the file at the latest.
pub const FLUSH_PERIOD: std::time::Duration = std::time::Duration::from_millis(100);

impl FileLogger2 {
    /// Creates `path`, writes the header (the instantiated tree and the TreeNodesModel of
    /// `factory`) and logs every later status change of `tree`.
    pub fn attach(path: &Path, tree: &mut Tree, factory: &Factory) -> std::io::Result<Self> {
        if tree.node_count() > usize::from(u16::MAX) {
            return Err(std::io::Error::other(
                "the .btlog format numbers nodes with 16 bits; this tree has more than 65535",
            ));
        }
        let mut w = BufWriter::new(File::create(path)?);
        let xml = format!(
            "<root BTCPP_format=\"4\">\n{}{}</root>\n",
            tree.instance_xml(),
            factory.tree_nodes_model()
        );
        w.write_all(b"BTCPP4-FileLogger2")?;
        w.write_all(&[1])?;
        let len = u32::try_from(xml.len())
            .map_err(|_| std::io::Error::other("tree XML is larger than 4 GiB"))?;
        w.write_all(&len.to_le_bytes())?;
        w.write_all(xml.as_bytes())?;
        let epoch_us = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as i64)
            .unwrap_or(0);
        w.write_all(&epoch_us.to_le_bytes())?;
        // The header and its epoch are on disk before the first tick.
        w.flush()?;
        let inner = Arc::new(Mutex::new(w));
        // The flusher holds the file weakly: it ends once the last handle is dropped (which
        // flushes what is left).
        let weak = Arc::downgrade(&inner);
        std::thread::Builder::new()
            .name("btlog-flush".into())
            .spawn(move || {
                loop {
                    std::thread::sleep(FLUSH_PERIOD);
                    let Some(w) = weak.upgrade() else { break };
                    // A full disk must not stop the tree; the error shows up at flush().
                    let _ = w.lock().unwrap_or_else(PoisonError::into_inner).flush();
                }
            })?;
        let sink = inner.clone();
        // Timestamps on the tree's clock: simulated time in a simulation, so that a replay in
        // Groot2 runs at the simulation's speed.
        let clock = tree.clock();
        let start = clock.now();
        tree.observe(move |ev| {
            if let Event::Status { uid, status, .. } = ev {
                let us = clock.now().saturating_sub(start).as_micros() as u64;
                let mut rec = [0u8; 9];
                rec[..6].copy_from_slice(&us.to_le_bytes()[..6]);
                rec[6..8].copy_from_slice(&(*uid as u16).to_le_bytes());
                rec[8] = status_byte(*status);
                let mut w = sink.lock().unwrap_or_else(PoisonError::into_inner);
                // A full disk must not stop the tree; the error shows up at flush().
                let _ = w.write_all(&rec);
            }
        });
        Ok(Self { inner })
    }

    /// Writes buffered records to the file.
    pub fn flush(&self) -> std::io::Result<()> {
        self.inner
            .lock()
            .unwrap_or_else(PoisonError::into_inner)
            .flush()
    }
}
