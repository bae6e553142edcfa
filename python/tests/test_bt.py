"""Behaviour trees from Python: Python nodes in BehaviorTree.CPP XML, their errors, halts,
the blackboard, and the law that a Python leaf is as good as the engine's own."""

import gc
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
