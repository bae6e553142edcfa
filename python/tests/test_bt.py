"""Behaviour trees from Python: Python nodes in BehaviorTree.CPP XML, their errors, halts,
the blackboard, and the law that a Python leaf is as good as the engine's own."""

import gc
import os
import tracemalloc

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sot_bt import bt


def xml(body, tree_id="Main"):
    return f'<root BTCPP_format="4"><BehaviorTree ID="{tree_id}">{body}</BehaviorTree></root>'


def test_load_errors_say_where():
    f = bt.Factory()
    with pytest.raises(bt.BtError, match="line 1"):
        f.load_text('<root BTCPP_format="4"><BehaviorTree ID="M"><Sequence></BehaviorTree></root>')
    f = bt.Factory()
    with pytest.raises(bt.BtError, match=r"line 1, column \d+: unknown node type \[NoSuchNode\]"):
        f.load_text(xml("<NoSuchNode/>"))


def test_a_raising_node_names_itself_and_the_tree_recovers():
    calls = []

    def flaky(ctx):
        calls.append(ctx.name)
        if len(calls) == 1:
            raise ValueError("sensor unplugged")
        return "SUCCESS"

    f = bt.Factory()
    f.register_action("Flaky", flaky)
    f.load_text(xml('<Sequence><Flaky name="grab"/></Sequence>'))
    tree = f.create_tree()
    with pytest.raises(bt.BtError) as e:
        tree.tick_exactly_once()
    assert "grab" in str(e.value) and "sensor unplugged" in str(e.value)
    tree.halt()
    assert tree.tick_exactly_once() == "SUCCESS"
    assert calls == ["grab", "grab"]


def test_bad_returns_and_registrations_are_errors():
    f = bt.Factory()
    f.register_action("Weird", lambda ctx: "MAYBE")
    f.load_text(xml("<Weird/>"))
    with pytest.raises(bt.BtError, match="MAYBE"):
        f.create_tree().tick_exactly_once()
    with pytest.raises(TypeError):
        f.register_action("NotANode", 42)

    class NoTick:
        pass

    with pytest.raises(TypeError, match="tick"):
        f.register_action("NoTick", NoTick)
    with pytest.raises(ValueError, match="port type"):
        f.register_action("BadPort", lambda ctx: "SUCCESS", ports=[bt.input_port("x", "quaternion")])


def test_a_running_python_node_is_halted_when_a_reactive_condition_fails():
    log = []

    class Move:
        def on_start(self, ctx):
            log.append("start")
            return "RUNNING"

        def on_running(self, ctx):
            log.append("running")
            return "RUNNING"

        def on_halted(self):
            log.append("halted")

    f = bt.Factory()
    f.register_action("Move", Move)
    f.register_condition("Clear", lambda ctx: ctx.get_input("clear"),
                         ports=[bt.input_port("clear", "bool")])
    f.load_text(xml('<ReactiveSequence><Clear clear="{clear}"/><Move/></ReactiveSequence>'))
    tree = f.create_tree()
    tree.set("clear", True)
    assert tree.tick_exactly_once() == "RUNNING"
    assert tree.tick_exactly_once() == "RUNNING"
    tree.set("clear", False)
    assert tree.tick_exactly_once() == "FAILURE"
    assert log == ["start", "running", "halted"]


def test_blackboard_values_round_trip():
    f = bt.Factory()
    seen = {}

    def read(ctx):
        for k in ("i", "d", "b", "s"):
            seen[k] = ctx.get_input(k)
        ctx.set_output("out", 41 + 1)
        return "SUCCESS"

    f.register_action("Read", read, ports=[
        bt.input_port("i", "int"), bt.input_port("d", "double"),
        bt.input_port("b", "bool"), bt.input_port("s", "string"),
        bt.output_port("out", "int")])
    f.load_text(xml('<Read i="{i}" d="{d}" b="{b}" s="{s}" out="{out}"/>'))
    tree = f.create_tree()
    tree.set("i", 7)
    tree.set("d", 2.5)
    tree.set("b", True)
    tree.set("s", "cube")
    assert tree.tick_exactly_once() == "SUCCESS"
    assert seen == {"i": 7, "d": 2.5, "b": True, "s": "cube"}
    assert tree.get("out") == 42
    assert tree.get("nothing") is None
    tree.set("v", [1.0, 2.5])
    assert tree.get("v") == "1;2.5"
    assert [n["type"] for n in tree.nodes()] == ["Read"]
    assert "Read" in f.models()


# A Python leaf returning what AlwaysSuccess / AlwaysFailure return must leave every node of
# any tree of controls and decorators in the status the engine's own leaves leave it.
CONTROLS = ["Sequence", "Fallback", "ReactiveSequence", "ReactiveFallback", "SequenceWithMemory"]
DECORATORS = ["Inverter", "ForceSuccess", "ForceFailure"]


def trees(depth):
    leaf = st.sampled_from(["S", "F"])
    if depth == 0:
        return leaf
    sub = trees(depth - 1)
    return st.one_of(
        leaf,
        st.tuples(st.sampled_from(DECORATORS), sub),
        st.tuples(st.sampled_from(CONTROLS), st.lists(sub, min_size=1, max_size=3)),
    )


def render(t, python):
    if t in ("S", "F"):
        if python:
            return "<PySuccess/>" if t == "S" else "<PyFailure/>"
        return "<AlwaysSuccess/>" if t == "S" else "<AlwaysFailure/>"
    kind, rest = t
    if kind in DECORATORS:
        return f"<{kind}>{render(rest, python)}</{kind}>"
    return f"<{kind}>" + "".join(render(c, python) for c in rest) + f"</{kind}>"


@settings(max_examples=200, deadline=None)
@given(trees(3))
def test_python_leaves_behave_like_the_engines_own(t):
    results = []
    for python in (False, True):
        f = bt.Factory()
        f.register_action("PySuccess", lambda ctx: "SUCCESS")
        f.register_action("PyFailure", lambda ctx: "FAILURE")
        f.load_text(xml(render(t, python)))
        tree = f.create_tree()
        statuses = [tree.tick_exactly_once()]
        statuses.append([n["status"] for n in tree.nodes()])
        statuses.append(tree.tick_exactly_once())
        results.append(statuses)
    assert results[0] == results[1]


def test_no_leak_over_many_ticks():
    f = bt.Factory()
    f.register_action("Step", lambda ctx: (ctx.set_output("n", ctx.get_input("n", 0) + 1), "SUCCESS")[1],
                      ports=[bt.inout_port("n", "int")])
    f.load_text(xml('<Sequence><Step n="{n}"/><Step n="{n}"/></Sequence>'))
    tree = f.create_tree()
    tree.set("n", 0)
    for _ in range(1000):
        tree.tick_exactly_once()
    gc.collect()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for _ in range(100_000):
        tree.tick_exactly_once()
    gc.collect()
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename"))
    assert grown < 64 * 1024, f"{grown} bytes more after 100k ticks"
    assert tree.get("n") == 2 * 101_000


def test_a_btlog_records_the_python_nodes_transitions(tmp_path):
    import struct

    f = bt.Factory()
    f.register_action("Step", lambda ctx: "SUCCESS")
    f.load_text(xml('<Sequence><Step name="one"/><Step name="two"/></Sequence>'))
    path = tmp_path / "run.btlog"
    tree = f.create_tree(btlog=path)
    assert tree.tick_exactly_once() == "SUCCESS"
    tree.flush_log()
    data = path.read_bytes()
    assert data.startswith(b"BTCPP4-FileLogger2")
    (n,) = struct.unpack_from("<I", data, 19)
    header = data[23:23 + n].decode()
    assert 'name="one"' in header and 'name="two"' in header and "Step" in header
    records = data[23 + n + 8:]
    assert len(records) % 9 == 0 and len(records) // 9 >= 4
    uids = {struct.unpack_from("<H", records, 9 * i + 6)[0] for i in range(len(records) // 9)}
    assert uids <= {1, 2, 3}


def test_a_groot2_publisher_listens_while_the_tree_lives():
    import socket

    def free_pair():
        # The publisher takes the port and the next one.
        for _ in range(50):
            with socket.socket() as a, socket.socket() as b:
                a.bind(("127.0.0.1", 0))
                port = a.getsockname()[1]
                try:
                    b.bind(("127.0.0.1", port + 1))
                except OSError:
                    continue
                return port
        raise AssertionError("no two free ports in a row")

    port = free_pair()
    f = bt.Factory()
    f.load_text(xml("<AlwaysSuccess/>"))
    tree = f.create_tree(groot2_port=port)
    with socket.create_connection(("127.0.0.1", port), timeout=5):
        pass
    assert tree.tick_exactly_once() == "SUCCESS"


def test_a_python_decorator_ticks_its_child_and_is_reset_as_the_builtins_are():
    class Retry2:
        """Ticks a failing child once more, in the same tick."""

        def tick(self, ctx):
            s = ctx.tick_child()
            if s == "FAILURE":
                ctx.reset_child()
                s = ctx.tick_child()
            return s

    seen = []

    def flaky(ctx):
        seen.append(len(seen))
        return "FAILURE" if len(seen) % 2 == 1 else "SUCCESS"

    f = bt.Factory()
    f.register_decorator("Retry2", Retry2)
    f.register_action("Flaky", flaky)
    f.load_text(xml('<Retry2 name="again"><Flaky name="f"/></Retry2>'))
    tree = f.create_tree()
    tree.watch()
    assert tree.tick_exactly_once() == "SUCCESS"
    assert seen == [0, 1]
    # RUNNING before the child's events; the child left IDLE when the decorator is done.
    events = [(p, s) for _, p, _, s in tree.transitions()]
    assert events[0] == ("again", "RUNNING")
    assert ("f", "IDLE") in events and events[-2:] == [("again", "SUCCESS"), ("again", "IDLE")]
    assert [n["status"] for n in tree.nodes()] == ["IDLE", "IDLE"]


def test_a_halted_python_decorator_halts_its_child_and_hears_it():
    halted = []

    class Gate:
        def tick(self, ctx):
            return ctx.tick_child()

        def on_halted(self):
            halted.append("gate")

    class Long:
        def on_start(self, ctx):
            return "RUNNING"

        def on_running(self, ctx):
            return "RUNNING"

        def on_halted(self):
            halted.append("long")

    f = bt.Factory()
    f.register_decorator("Gate", Gate)
    f.register_action("Long", Long)
    f.load_text(xml('<ReactiveSequence><CheckBool value="{go}"/><Gate><Long/></Gate></ReactiveSequence>')
                .replace("<CheckBool", "<ScriptCondition code=\"go\"").replace(' value="{go}"', ""))
    tree = f.create_tree()
    tree.set("go", True)
    assert tree.tick_exactly_once() == "RUNNING"
    tree.set("go", False)
    assert tree.tick_exactly_once() == "FAILURE"
    assert halted == ["long", "gate"]
    assert all(n["status"] == "IDLE" for n in tree.nodes())


@settings(max_examples=100, deadline=None)
@given(trees(3))
def test_a_python_inverter_is_the_builtin_inverter(t):
    """Law: wrapping every leaf in a Python inverter gives the statuses of the built-in one."""

    def inverted(node, python):
        if node in ("S", "F"):
            tag = "PyInverter" if python else "Inverter"
            leaf = "AlwaysSuccess" if node == "S" else "AlwaysFailure"
            return f"<{tag}><{leaf}/></{tag}>"
        kind, rest = node
        if kind in DECORATORS:
            return f"<{kind}>{inverted(rest, python)}</{kind}>"
        return f"<{kind}>" + "".join(inverted(c, python) for c in rest) + f"</{kind}>"

    def py_inverter(ctx):
        s = ctx.tick_child()
        return {"SUCCESS": "FAILURE", "FAILURE": "SUCCESS"}.get(s, s)

    results = []
    for python in (False, True):
        f = bt.Factory()
        f.register_decorator("PyInverter", py_inverter)
        f.load_text(xml(inverted(t, python)))
        tree = f.create_tree()
        tree.watch()
        r = [tree.tick_exactly_once(), [n["status"] for n in tree.nodes()], tree.tick_exactly_once()]
        r.append([(s0, s1) for _, _, s0, s1 in tree.transitions()])
        results.append(r)
    assert results[0] == results[1]


def test_vector_ports_are_numpy_arrays_both_ways():
    np = pytest.importorskip("numpy")

    def scale(ctx):
        v = ctx.get_input("v")
        assert isinstance(v, np.ndarray) and v.dtype == np.float64
        ctx.set_output("out", v * ctx.get_input("k"))
        return "SUCCESS"

    f = bt.Factory()
    f.register_action("Scale", scale, ports=[bt.input_port("v", "vector"), bt.input_port("k", "double", "2"),
                                             bt.output_port("out", "vector")])
    f.load_text(xml('<Sequence><Scale v="1;2.5;-3" out="{a}"/><Scale v="{a}" k="0.5" out="{b}"/></Sequence>'))
    tree = f.create_tree()
    assert tree.tick_exactly_once() == "SUCCESS"
    assert tree.get("a") == "2;5;-6"  # BehaviorTree.CPP's text for a std::vector<double>
    np.testing.assert_array_equal(tree.get_array("a"), [2.0, 5.0, -6.0])
    np.testing.assert_array_equal(tree.get_array("b"), [1.0, 2.5, -3.0])
    tree.set("a", np.array([0.25, 4.0]))
    np.testing.assert_array_equal(tree.get_array("a"), [0.25, 4.0])
    with pytest.raises(ValueError, match="vector port|port type"):
        f.register_action("Bad", scale, ports=[bt.input_port("v", "matrix")])


def test_entries_by_name_and_a_context_kept_past_its_call():
    kept = []

    def bump(ctx):
        kept.append(ctx)
        ctx.set_entry("hits", (ctx.get_entry("hits") or 0) + 1)
        return "SUCCESS"

    f = bt.Factory()
    f.register_action("Bump", bump)
    f.load_text(xml("<Sequence><Bump/><Bump/></Sequence>"))
    tree = f.create_tree()
    tree.tick_exactly_once()
    assert tree.get("hits") == 2
    with pytest.raises(bt.BtError, match="outside its node's call"):
        kept[0].get_entry("hits")
    assert kept[0].name == "Bump"


def test_no_leak_over_100k_ticks_by_rss():
    """The process's resident memory does not grow with ticks of Python nodes and decorators."""

    def rss_kib():
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") // 1024

    f = bt.Factory()
    f.register_action("Step", lambda ctx: (ctx.set_entry("n", (ctx.get_entry("n") or 0) + 1), "SUCCESS")[1])
    f.register_decorator("Pass", lambda ctx: ctx.tick_child())
    f.load_text(xml("<Sequence><Pass><Step/></Pass><Step/></Sequence>"))
    tree = f.create_tree()
    for _ in range(5000):
        tree.tick_exactly_once()
    gc.collect()
    before = rss_kib()
    for _ in range(100_000):
        tree.tick_exactly_once()
    gc.collect()
    grown = rss_kib() - before
    assert grown < 4096, f"RSS grew {grown} KiB over 100k ticks"
    assert tree.get("n") == 2 * 105_000
