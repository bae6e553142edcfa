//! bt-core for Python: load BehaviorTree.CPP XML, register Python nodes, tick.
//!
//! A Python node gets a `NodeContext` for the length of its call: its ports (as the declared
//! types say: bool, int, float, str, and numpy arrays for `vector` ports), the blackboard by
//! name, and for a decorator its child. An exception in a node becomes the tick's error,
//! naming the node; the tree stays as it was and can be halted or ticked again.

use std::cell::Cell;
use std::sync::Mutex;

use bt_core::{
    Behavior, Ctx, NodeKind, NodeManifest, NodeStatus, PortDecl, PortType, TickError, TickMode,
    Value,
};
use pyo3::exceptions::{PyRuntimeError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyType};

pyo3::create_exception!(
    sot_bt.bt,
    BtError,
    PyRuntimeError,
    "A behaviour-tree error: a file or text that does not load (with file, line and column), \
     a tree that cannot be made, or a tick that failed (naming the node)."
);

fn load_error(e: impl std::fmt::Display) -> PyErr {
    BtError::new_err(e.to_string())
}

fn port_type(name: &str) -> PyResult<PortType> {
    Ok(match name {
        "any" => PortType::Any,
        "bool" => PortType::Bool,
        "int" => PortType::Int,
        "int64" => PortType::Int64,
        "uint" => PortType::UInt,
        "double" | "float" => PortType::Double,
        "string" | "str" => PortType::String,
        "status" => PortType::Status,
        // BehaviorTree.CPP's std::vector<double>: "1;2;3" on the blackboard.
        "vector" | "ndarray" => PortType::String,
        other => {
            return Err(PyValueError::new_err(format!(
                "port type `{other}`: expected any, bool, int, int64, uint, double, string, \
                 status or vector (a numpy array of float64)"
            )));
        }
    })
}

/// A port declaration from Python: `(direction, name, type, default, description)`, with
/// the last three optional (`input_port(...)` and friends build them).
fn port_decl(item: &Bound<'_, PyAny>) -> PyResult<(PortDecl, bool)> {
    let t: Vec<Option<String>> = item.extract().map_err(|_| {
        PyTypeError::new_err(
            "a port is (direction, name[, type[, default[, description]]]), for example \
             bt.input_port(\"n\", \"int\")",
        )
    })?;
    let get = |i: usize| t.get(i).cloned().flatten();
    let (Some(dir), Some(name)) = (get(0), get(1)) else {
        return Err(PyTypeError::new_err("a port needs a direction and a name"));
    };
    let ty_name = get(2).unwrap_or_else(|| "any".into());
    let ty = port_type(&ty_name)?;
    let vector = matches!(ty_name.as_str(), "vector" | "ndarray");
    let default = get(3);
    let description = get(4).unwrap_or_default();
    let decl = match dir.as_str() {
        "input" => PortDecl::input(&name, ty, default.as_deref(), &description),
        "output" => PortDecl::output(&name, ty, &description),
        "inout" => PortDecl::inout(&name, ty, default.as_deref(), &description),
        other => {
            return Err(PyValueError::new_err(format!(
                "port direction `{other}`: expected input, output or inout"
            )));
        }
    };
    Ok((decl, vector))
}

/// A vector entry (`"1;2;3"`, BehaviorTree.CPP's text for a vector of numbers) as a numpy
/// array of float64.
fn to_array<'py>(py: Python<'py>, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    let xs: Vec<f64> = match v {
        Value::Int(i) => vec![*i as f64],
        Value::Double(d) => vec![*d],
        Value::Str(s) if s.trim().is_empty() => Vec::new(),
        Value::Str(s) => s
            .split(';')
            .map(|p| {
                p.trim().parse::<f64>().map_err(|_| {
                    PyValueError::new_err(format!("`{s}` is not a vector of numbers (a;b;c)"))
                })
            })
            .collect::<PyResult<_>>()?,
    };
    Ok(numpy::PyArray1::from_vec(py, xs).into_any())
}

fn to_py<'py>(py: Python<'py>, ty: PortType, v: &Value) -> PyResult<Bound<'py, PyAny>> {
    Ok(match (ty, v) {
        (PortType::Bool, Value::Int(i)) => (*i != 0).into_pyobject(py)?.to_owned().into_any(),
        (PortType::Bool, Value::Str(s)) => bt_core::value::parse_bool(s)
            .map_err(PyValueError::new_err)?
            .into_pyobject(py)?
            .to_owned()
            .into_any(),
        (_, Value::Int(i)) => i.into_pyobject(py)?.into_any(),
        (_, Value::Double(d)) => d.into_pyobject(py)?.into_any(),
        (_, Value::Str(s)) => s.into_pyobject(py)?.into_any(),
    })
}

fn from_py(v: &Bound<'_, PyAny>) -> PyResult<Value> {
    // bool before int: a Python bool is an int too.
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(Value::Int(i64::from(b.is_true())));
    }
    if let Ok(i) = v.extract::<i64>() {
        return Ok(Value::Int(i));
    }
    if let Ok(d) = v.extract::<f64>() {
        return Ok(Value::Double(d));
    }
    if let Ok(s) = v.extract::<String>() {
        return Ok(Value::Str(s));
    }
    if let Ok(xs) = v.extract::<Vec<f64>>() {
        // BehaviorTree.CPP's text for a vector of numbers.
        let parts: Vec<String> = xs.iter().map(|x| x.to_string()).collect();
        return Ok(Value::Str(parts.join(";")));
    }
    Err(PyTypeError::new_err(
        "a blackboard value is a bool, an int, a float, a str or a sequence of numbers",
    ))
}

fn status_of(v: &Bound<'_, PyAny>, node: &str) -> Result<NodeStatus, String> {
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(if b.is_true() {
            NodeStatus::Success
        } else {
            NodeStatus::Failure
        });
    }
    let s: String = v.extract().map_err(|_| {
        format!("node `{node}` returned neither a status (\"SUCCESS\", \"FAILURE\", \"RUNNING\") nor a bool")
    })?;
    match NodeStatus::parse(&s) {
        Some(st @ (NodeStatus::Success | NodeStatus::Failure | NodeStatus::Running)) => Ok(st),
        _ => Err(format!(
            "node `{node}` returned `{s}`; expected SUCCESS, FAILURE or RUNNING"
        )),
    }
}

/// What a Python node sees of its tick: valid only while the node's method runs.
#[pyclass(module = "sot_bt.bt", unsendable)]
pub struct NodeContext {
    name: String,
    // The declared ports: name, type, whether a vector (numpy) port.
    ports: Vec<(String, PortType, bool)>,
    // The tick's `Ctx` while the node's method runs; null before and after. The Python code
    // may keep the object: every method checks.
    live: Cell<*mut ()>,
}

impl NodeContext {
    // Why unsafe: the Python method must reach the tick's `Ctx` (to read ports and entries by
    // name, and to tick a decorator's child) while Rust is inside `Behavior::tick` with that
    // `Ctx` borrowed; a safe handle would need the borrow to outlive the call, which PyO3
    // objects can. The pointer is live only during the call and checked on every use.
    #[allow(unsafe_code)]
    fn with_ctx<R>(&self, f: impl FnOnce(&mut Ctx<'_>) -> Result<R, TickError>) -> PyResult<R> {
        let p = self.live.get();
        if p.is_null() {
            return Err(BtError::new_err(format!(
                "the context of node `{}` was used outside its node's call",
                self.name
            )));
        }
        // SAFETY: `p` comes from the `&mut Ctx` that `PyNode::call` holds and does not touch
        // while the Python method runs (the only time `p` is non-null); the class is
        // unsendable, so only the thread running that call reaches it.
        let ctx = unsafe { &mut *p.cast::<Ctx<'static>>() };
        f(ctx).map_err(tick_error)
    }

    fn port(&self, port: &str) -> PyResult<(PortType, bool)> {
        self.ports
            .iter()
            .find(|(n, _, _)| n == port)
            .map(|(_, t, v)| (*t, *v))
            .ok_or_else(|| {
                PyValueError::new_err(format!("node `{}` has no port `{port}`", self.name))
            })
    }
}

#[pymethods]
impl NodeContext {
    /// The node's name (its `name` attribute, or its type).
    #[getter]
    fn name(&self) -> &str {
        &self.name
    }

    /// The node's status before this call: "IDLE" on a first tick, "RUNNING" after.
    #[getter]
    fn status(&self) -> PyResult<&'static str> {
        self.with_ctx(|c| Ok(c.status().as_str()))
    }

    /// An input port's value as its declared type says (a numpy array for a `vector` port;
    /// `default` when the entry is unset).
    #[pyo3(signature = (port, default = None))]
    fn get_input<'py>(
        &self,
        py: Python<'py>,
        port: &str,
        default: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyAny>> {
        let (ty, vector) = self.port(port)?;
        match self.with_ctx(|c| c.input(port))? {
            Some(v) if vector => to_array(py, &v),
            Some(v) => to_py(py, ty, &v),
            None => Ok(default.unwrap_or_else(|| py.None().into_bound(py))),
        }
    }

    /// Sets an output port now (a numpy array or a sequence of numbers becomes `"a;b;c"`).
    fn set_output(&self, port: &str, value: Bound<'_, PyAny>) -> PyResult<()> {
        self.port(port)?;
        let v = from_py(&value)?;
        self.with_ctx(|c| c.output(port, v))
    }

    /// A blackboard entry by name, in the node's blackboard (`None` when absent or unset).
    fn get_entry<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let found = self.with_ctx(|c| {
            let (bbs, bb) = c.blackboard();
            Ok(bbs
                .get(bb, key)
                .and_then(|e| e.value.clone().map(|v| (e.ty, v))))
        })?;
        match found {
            Some((ty, v)) => to_py(py, ty, &v),
            None => Ok(py.None().into_bound(py)),
        }
    }

    /// Sets a blackboard entry by name, in the node's blackboard.
    fn set_entry(&self, key: &str, value: Bound<'_, PyAny>) -> PyResult<()> {
        let v = from_py(&value)?;
        self.with_ctx(|c| c.bb_set(key, v))
    }

    /// A decorator's child: ticks it once and returns its status.
    fn tick_child(&self) -> PyResult<&'static str> {
        self.with_ctx(|c| {
            if c.child_count() == 0 {
                return Err(c.error("tick_child: this node has no child"));
            }
            Ok(c.tick_child(0)?.as_str())
        })
    }

    /// A decorator's child: halts it if it runs and resets it to IDLE.
    fn reset_child(&self) -> PyResult<()> {
        self.with_ctx(|c| c.reset_children())
    }

    /// A decorator's child's status.
    #[getter]
    fn child_status(&self) -> PyResult<&'static str> {
        self.with_ctx(|c| {
            if c.child_count() == 0 {
                return Err(c.error("child_status: this node has no child"));
            }
            Ok(c.child_status(0).as_str())
        })
    }
}

/// How a Python node type behaves.
#[derive(Clone, Copy, PartialEq)]
enum Style {
    /// A function `f(ctx)`, called on every tick.
    Function,
    /// An instance with `tick(ctx)`.
    Ticking,
    /// An instance with `on_start(ctx)`, `on_running(ctx)` and optionally `on_halted()`.
    Stateful,
}

/// What the node is to the tree.
#[derive(Clone, Copy, PartialEq)]
enum Role {
    Action,
    Condition,
    Decorator,
}

struct PyNode {
    obj: Py<PyAny>,
    style: Style,
    ports: Vec<(String, PortType, bool)>,
    role: Role,
}

impl PyNode {
    fn call(&mut self, ctx: &mut Ctx<'_>, method: &str) -> Result<NodeStatus, TickError> {
        let name = ctx.name().to_owned();
        if self.role == Role::Decorator {
            // As the built-in decorators: RUNNING before the child's events.
            ctx.set_status(NodeStatus::Running);
        }
        let live: *mut Ctx<'_> = ctx;
        let r = Python::attach(|py| {
            let node_ctx = Py::new(
                py,
                NodeContext {
                    name: name.clone(),
                    ports: self.ports.clone(),
                    live: Cell::new(live.cast()),
                },
            )
            .map_err(|e| e.to_string())?;
            let obj = self.obj.bind(py);
            let result = if self.style == Style::Function {
                obj.call1((node_ctx.clone_ref(py),))
            } else {
                obj.call_method1(method, (node_ctx.clone_ref(py),))
            };
            // The context is dead from here on, whatever Python kept of it.
            node_ctx.borrow(py).live.set(std::ptr::null_mut());
            let result = result.map_err(|e| {
                let tb = e
                    .traceback(py)
                    .and_then(|t| t.format().ok())
                    .unwrap_or_default();
                format!(
                    "Python raised {e}{}",
                    if tb.is_empty() {
                        String::new()
                    } else {
                        format!("\n{tb}")
                    }
                )
            })?;
            if self.role == Role::Condition {
                let b: bool = result
                    .is_truthy()
                    .map_err(|e| format!("condition `{name}`: {e}"))?;
                Ok(if b {
                    NodeStatus::Success
                } else {
                    NodeStatus::Failure
                })
            } else {
                status_of(&result, &name)
            }
        });
        let status = r.map_err(|m| ctx.error(&m))?;
        if self.role == Role::Decorator && status.is_completed() {
            // As the built-in decorators: a decorator that is done leaves its child IDLE.
            ctx.reset_children()?;
        }
        Ok(status)
    }
}

impl Behavior for PyNode {
    fn tick(&mut self, ctx: &mut Ctx<'_>) -> Result<NodeStatus, TickError> {
        match self.style {
            Style::Function | Style::Ticking => self.call(ctx, "tick"),
            Style::Stateful => match ctx.status() {
                NodeStatus::Running => self.call(ctx, "on_running"),
                _ => self.call(ctx, "on_start"),
            },
        }
    }

    fn halt(&mut self, ctx: &mut Ctx<'_>) -> Result<(), TickError> {
        if self.role == Role::Decorator {
            ctx.reset_children()?;
        }
        let has_on_halted = self.style != Style::Function || self.role == Role::Decorator;
        if has_on_halted && ctx.status() == NodeStatus::Running {
            let r = Python::attach(|py| {
                let obj = self.obj.bind(py);
                if obj.hasattr("on_halted").unwrap_or(false) {
                    obj.call_method0("on_halted")
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                } else {
                    Ok(())
                }
            });
            r.map_err(|m| ctx.error(&format!("on_halted: Python raised {m}")))?;
        }
        Ok(())
    }
}

/// Loads trees and makes them; Python node types are registered here.
#[pyclass(module = "sot_bt.bt")]
pub struct Factory {
    inner: Mutex<bt_core::Factory>,
}

impl Factory {
    fn lock(&self) -> std::sync::MutexGuard<'_, bt_core::Factory> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn register_py(
        &self,
        id: &str,
        obj: Bound<'_, PyAny>,
        ports: Option<Bound<'_, PyList>>,
        role: Role,
    ) -> PyResult<()> {
        let condition = role == Role::Condition;
        let ports: Vec<(PortDecl, bool)> = match ports {
            Some(l) => l.iter().map(|p| port_decl(&p)).collect::<PyResult<_>>()?,
            None => match obj.getattr("provided_ports") {
                // A class may say its ports itself, as BT.CPP's providedPorts().
                Ok(f) => f
                    .call0()?
                    .cast::<PyList>()
                    .map_err(|_| PyTypeError::new_err("provided_ports() must return a list"))?
                    .iter()
                    .map(|p| port_decl(&p))
                    .collect::<PyResult<_>>()?,
                Err(_) => Vec::new(),
            },
        };
        let is_class = obj.is_instance_of::<PyType>();
        let style = if !is_class {
            if !obj.is_callable() {
                return Err(PyTypeError::new_err(format!(
                    "`{id}`: expected a class or a function"
                )));
            }
            Style::Function
        } else if obj.hasattr("on_start")? && obj.hasattr("on_running")? {
            Style::Stateful
        } else if obj.hasattr("tick")? {
            Style::Ticking
        } else {
            return Err(PyTypeError::new_err(format!(
                "`{id}`: a node class needs tick(ctx), or on_start(ctx) and on_running(ctx)"
            )));
        };
        if condition && style == Style::Stateful {
            return Err(PyTypeError::new_err(format!(
                "`{id}`: a condition is a function or a class with tick(ctx), not stateful"
            )));
        }
        if role == Role::Decorator && style == Style::Stateful {
            return Err(PyTypeError::new_err(format!(
                "`{id}`: a decorator is a function or a class with tick(ctx) that calls ctx.tick_child()"
            )));
        }
        let class: Py<PyAny> = obj.unbind();
        let decls: Vec<(String, PortType, bool)> = ports
            .iter()
            .map(|(d, v)| (d.name.clone(), d.ty, *v))
            .collect();
        let manifest = NodeManifest {
            id: id.to_owned(),
            kind: match role {
                Role::Condition => NodeKind::Condition,
                Role::Action => NodeKind::Action,
                Role::Decorator => NodeKind::Decorator,
            },
            ports: ports.into_iter().map(|(d, _)| d).collect(),
            builder: Box::new(move |_| {
                let obj = Python::attach(|py| {
                    if is_class {
                        class
                            .bind(py)
                            .call0()
                            .map(Bound::unbind)
                            .map_err(|e| e.to_string())
                    } else {
                        Ok(class.clone_ref(py))
                    }
                })?;
                Ok(Box::new(PyNode {
                    obj,
                    style,
                    ports: decls.clone(),
                    role,
                }))
            }),
        };
        self.lock().register(manifest).map_err(load_error)
    }
}

#[pymethods]
impl Factory {
    #[new]
    fn new() -> Self {
        Self {
            inner: Mutex::new(bt_core::Factory::new()),
        }
    }

    /// Registers an action: a function `f(ctx) -> status`, a class with `tick(ctx)`, or a
    /// stateful class with `on_start(ctx)`, `on_running(ctx)` and optionally `on_halted()`
    /// (one instance per node). `ports` (or the class's `provided_ports()`) declares its
    /// ports.
    #[pyo3(signature = (id, node, ports = None))]
    fn register_action(
        &self,
        id: &str,
        node: Bound<'_, PyAny>,
        ports: Option<Bound<'_, PyList>>,
    ) -> PyResult<()> {
        self.register_py(id, node, ports, Role::Action)
    }

    /// Registers a condition: a function `f(ctx) -> bool` (or a class with `tick`).
    #[pyo3(signature = (id, node, ports = None))]
    fn register_condition(
        &self,
        id: &str,
        node: Bound<'_, PyAny>,
        ports: Option<Bound<'_, PyList>>,
    ) -> PyResult<()> {
        self.register_py(id, node, ports, Role::Condition)
    }

    /// Registers a decorator: a function `f(ctx)` or a class with `tick(ctx)` (one
    /// instance per node) that calls `ctx.tick_child()` and returns a status. As
    /// BehaviorTree.CPP's decorators: the node is RUNNING while its code runs, a decorator
    /// that returns SUCCESS or FAILURE leaves its child reset to IDLE, and a halt halts the
    /// child (then calls the class's `on_halted()`, if it has one).
    #[pyo3(signature = (id, node, ports = None))]
    fn register_decorator(
        &self,
        id: &str,
        node: Bound<'_, PyAny>,
        ports: Option<Bound<'_, PyList>>,
    ) -> PyResult<()> {
        self.register_py(id, node, ports, Role::Decorator)
    }

    /// Loads trees from XML text (BehaviorTree.CPP format 4).
    fn load_text(&self, xml: &str) -> PyResult<()> {
        self.lock().load_text(xml).map_err(load_error)
    }

    /// Loads trees from a file, with its includes.
    fn load_file(&self, path: std::path::PathBuf) -> PyResult<()> {
        self.lock().load_file(&path).map_err(load_error)
    }

    /// Makes a tree: the main one, or `tree_id`. `btlog` writes every status change to a
    /// `.btlog` file (BehaviorTree.CPP's FileLogger2, which Groot2 replays); `groot2_port`
    /// serves the tree to Groot2 live (REP on the port, PUB on the next, on `groot2_host`).
    #[pyo3(signature = (tree_id = None, btlog = None, groot2_port = None, groot2_host = "127.0.0.1"))]
    fn create_tree(
        &self,
        tree_id: Option<&str>,
        btlog: Option<std::path::PathBuf>,
        groot2_port: Option<u16>,
        groot2_host: &str,
    ) -> PyResult<Tree> {
        let factory = self.lock();
        let mut tree = factory.create_tree(tree_id).map_err(load_error)?;
        let logger = match &btlog {
            Some(p) => Some(
                bt_core::log::FileLogger2::attach(p, &mut tree, &factory)
                    .map_err(|e| BtError::new_err(format!("{}: {e}", p.display())))?,
            ),
            None => None,
        };
        let publisher = match groot2_port {
            Some(port) => Some(
                bt_core::groot2::Groot2Publisher::attach_on(&mut tree, &factory, groot2_host, port)
                    .map_err(load_error)?,
            ),
            None => None,
        };
        Ok(Tree {
            inner: Mutex::new(tree),
            logger,
            _publisher: publisher,
            events: None,
        })
    }

    /// The `<TreeNodesModel>` of every registered node type, for Groot2.
    fn models(&self) -> String {
        self.lock().tree_nodes_model()
    }
}

/// A tree made by a [`Factory`].
#[pyclass(module = "sot_bt.bt")]
pub struct Tree {
    inner: Mutex<bt_core::Tree>,
    logger: Option<bt_core::log::FileLogger2>,
    // Serves while the tree lives.
    _publisher: Option<bt_core::groot2::Groot2Publisher>,
    // Status changes since the last `transitions()`, once `watch()` was called.
    events: Option<std::sync::Arc<Mutex<Vec<Transition>>>>,
}

/// (uid, path, previous status, new status).
type Transition = (u32, String, &'static str, &'static str);

impl Tree {
    fn lock(&self) -> std::sync::MutexGuard<'_, bt_core::Tree> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }
}

fn tick_error(e: TickError) -> PyErr {
    BtError::new_err(e.0)
}

#[pymethods]
impl Tree {
    /// One tick of the root; returns "SUCCESS", "FAILURE" or "RUNNING".
    fn tick_exactly_once(&self) -> PyResult<&'static str> {
        Ok(self
            .lock()
            .tick(TickMode::ExactlyOnce)
            .map_err(tick_error)?
            .as_str())
    }

    /// BehaviorTree.CPP's `tickOnce`: ticks again while the root is RUNNING and a node asked
    /// to be woken.
    fn tick_once(&self) -> PyResult<&'static str> {
        Ok(self
            .lock()
            .tick(TickMode::Once)
            .map_err(tick_error)?
            .as_str())
    }

    /// Ticks until the root is no longer RUNNING, sleeping `sleep` s between ticks (at most
    /// `max_ticks` ticks; `BtError` past them).
    #[pyo3(signature = (sleep = 0.01, max_ticks = 1_000_000))]
    fn tick_while_running(
        &self,
        py: Python<'_>,
        sleep: f64,
        max_ticks: u64,
    ) -> PyResult<&'static str> {
        if !(sleep.is_finite() && sleep >= 0.0) {
            return Err(PyValueError::new_err(
                "sleep must be a number of seconds ≥ 0",
            ));
        }
        for _ in 0..max_ticks {
            let s = self.lock().tick(TickMode::Once).map_err(tick_error)?;
            if s != NodeStatus::Running {
                return Ok(s.as_str());
            }
            if sleep > 0.0 {
                py.detach(|| std::thread::sleep(std::time::Duration::from_secs_f64(sleep)));
            }
            py.check_signals()?;
        }
        Err(BtError::new_err(format!(
            "still RUNNING after {max_ticks} ticks"
        )))
    }

    /// Writes the `.btlog`'s buffered records out now (they also go out every 100 ms, and
    /// when the tree is dropped).
    fn flush_log(&self) -> PyResult<()> {
        match &self.logger {
            Some(l) => l.flush().map_err(|e| BtError::new_err(e.to_string())),
            None => Err(BtError::new_err("this tree was made without btlog=")),
        }
    }

    /// Halts every running node.
    fn halt(&self) -> PyResult<()> {
        self.lock().halt_tree().map_err(tick_error)
    }

    /// The root's status.
    #[getter]
    fn status(&self) -> &'static str {
        self.lock().root_status().as_str()
    }

    /// A main-tree blackboard entry (`None` when absent or unset).
    fn get<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let t = self.lock();
        let bbs = t.blackboards();
        match bbs.get(0, key) {
            Some(e) => match &e.value {
                Some(v) => to_py(py, e.ty, v),
                None => Ok(py.None().into_bound(py)),
            },
            None => Ok(py.None().into_bound(py)),
        }
    }

    /// A main-tree entry holding a vector (`"1;2;3"`, as BehaviorTree.CPP writes a
    /// `std::vector<double>`) as a numpy array of float64 (`None` when absent or unset).
    fn get_array<'py>(&self, py: Python<'py>, key: &str) -> PyResult<Bound<'py, PyAny>> {
        let t = self.lock();
        let bbs = t.blackboards();
        match bbs.get(0, key).and_then(|e| e.value.as_ref()) {
            Some(v) => to_array(py, v),
            None => Ok(py.None().into_bound(py)),
        }
    }

    /// Starts recording every node's status changes, for [`transitions`](Self::transitions).
    fn watch(&mut self) {
        if self.events.is_some() {
            return;
        }
        let events: std::sync::Arc<Mutex<Vec<Transition>>> = std::sync::Arc::default();
        let sink = events.clone();
        self.lock().observe(move |ev| {
            if let bt_core::Event::Status {
                uid,
                path,
                prev,
                status,
            } = ev
            {
                sink.lock().unwrap_or_else(|p| p.into_inner()).push((
                    *uid,
                    (*path).to_owned(),
                    prev.as_str(),
                    status.as_str(),
                ));
            }
        });
        self.events = Some(events);
    }

    /// The status changes since the last call, as `(uid, path, prev, status)`, in order
    /// (after [`watch`](Self::watch)).
    fn transitions(&self) -> PyResult<Vec<Transition>> {
        match &self.events {
            Some(e) => Ok(std::mem::take(
                &mut *e.lock().unwrap_or_else(|p| p.into_inner()),
            )),
            None => Err(BtError::new_err("call watch() first")),
        }
    }

    /// Sets a main-tree blackboard entry.
    fn set(&self, key: &str, value: Bound<'_, PyAny>) -> PyResult<()> {
        let v = from_py(&value)?;
        let t = self.lock();
        let mut bbs = t.blackboards();
        bbs.set(0, key, v).map_err(BtError::new_err)
    }

    /// `[{"uid", "path", "name", "type", "status"}]` in creation order.
    fn nodes<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyList>> {
        let t = self.lock();
        let out = PyList::empty(py);
        for n in t.nodes() {
            let d = PyDict::new(py);
            d.set_item("uid", n.uid)?;
            d.set_item("path", n.path)?;
            d.set_item("name", n.name)?;
            d.set_item("type", n.type_id)?;
            d.set_item("status", n.status.as_str())?;
            out.append(d)?;
        }
        Ok(out)
    }
}

/// `("input", name, type, default, description)`.
#[pyfunction]
#[pyo3(signature = (name, r#type = "any", default = None, description = ""))]
fn input_port(
    name: &str,
    r#type: &str,
    default: Option<&str>,
    description: &str,
) -> (String, String, String, Option<String>, String) {
    (
        "input".into(),
        name.into(),
        r#type.into(),
        default.map(str::to_owned),
        description.into(),
    )
}

/// `("output", name, type, None, description)`.
#[pyfunction]
#[pyo3(signature = (name, r#type = "any", description = ""))]
fn output_port(
    name: &str,
    r#type: &str,
    description: &str,
) -> (String, String, String, Option<String>, String) {
    (
        "output".into(),
        name.into(),
        r#type.into(),
        None,
        description.into(),
    )
}

/// `("inout", name, type, default, description)`.
#[pyfunction]
#[pyo3(signature = (name, r#type = "any", default = None, description = ""))]
fn inout_port(
    name: &str,
    r#type: &str,
    default: Option<&str>,
    description: &str,
) -> (String, String, String, Option<String>, String) {
    (
        "inout".into(),
        name.into(),
        r#type.into(),
        default.map(str::to_owned),
        description.into(),
    )
}

/// Adds the behaviour-tree classes and functions to the module.
pub fn add(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Factory>()?;
    m.add_class::<Tree>()?;
    m.add_class::<NodeContext>()?;
    m.add_function(wrap_pyfunction!(input_port, m)?)?;
    m.add_function(wrap_pyfunction!(output_port, m)?)?;
    m.add_function(wrap_pyfunction!(inout_port, m)?)?;
    m.add("BtError", m.py().get_type::<BtError>())?;
    Ok(())
}
