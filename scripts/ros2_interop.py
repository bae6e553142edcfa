#!/usr/bin/env python3
"""sot-bt against an independent ROS 2 participant on rmw_zenoh: zenoh-ros2-sdk (PyPI), through
a Zenoh router (zenohd, crates.io), as rmw_zenoh deploys it. Run by scripts/ros2-interop, which
installs both; see README, "ROS 2".

Each check prints `PASS name: what was seen` or `FAIL name: why`; the exit code is the number
of failures. Waits are hang guards, not timings under test: the times printed are measured.

  ros2_interop.py --sotbt target/release/sotbt --zenohd target/tools/bin/zenohd --out DIR
  ros2_interop.py peer-robot --port P ...      (a ROS 2 "robot", run by the checks)
  ros2_interop.py peer-controller --port P ... (a ROS 2 "controller", run by the checks)
"""

import argparse
import json
import math
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time

# The ROS 2 message definitions the checks use, as the .msg files of ROS 2 Jazzy declare them
# (fields, types and defaults; comments left out, as they do not enter the type hash). The SDK
# reads them from a local folder (its registry's `messages_dir`) and computes each type's
# RIHS01 hash itself: the hash in its keys must equal the one sot-bt puts in its own.
MSGS = {
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\n"
        "float64[] velocity\nfloat64[] effort\n"
    ),
    "std_msgs/msg/MultiArrayDimension": "string label\nuint32 size\nuint32 stride\n",
    "std_msgs/msg/MultiArrayLayout": "MultiArrayDimension[] dim\nuint32 data_offset\n",
    "std_msgs/msg/Float64MultiArray": "MultiArrayLayout layout\nfloat64[] data\n",
    "std_msgs/msg/String": "string data\n",
}

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
Q0 = [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
STATE = "/joint_states"
COMMAND = "/velocity_controller/commands"
STATUS = "/sotbt/link_status"


def sdk(out_dir, port):
    """The SDK, with its message registry on our folder (no download from the network), and
    its one shared session on the router at `port`."""
    d = os.path.join(out_dir, "msgs")
    for name, text in MSGS.items():
        p = os.path.join(d, name + ".msg")
        os.makedirs(os.path.dirname(p), exist_ok=True)
        with open(p, "w") as f:
            f.write(text)
    from zenoh_ros2_sdk.message_registry import get_registry

    get_registry(d)
    import zenoh_ros2_sdk
    from zenoh_ros2_sdk.session import ZenohSession

    # The SDK opens one session per process, on the first call that needs it, with the
    # router of that call (127.0.0.1:7447 for get_message_class): open it first, on ours.
    ZenohSession.get_instance("127.0.0.1", port)
    return zenoh_ros2_sdk


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(cond, guard_s, what):
    """Polls `cond` until it is true; seconds it took. Fails after `guard_s` (a hang guard)."""
    t0 = time.monotonic()
    while True:
        v = cond()
        if v:
            return time.monotonic() - t0
        if time.monotonic() - t0 > guard_s:
            raise AssertionError(f"not within {guard_s} s: {what}")
        time.sleep(0.01)


class Proc:
    """A child process with its output in files."""

    def __init__(self, args, out_dir, tag, env=None):
        self.tag = tag
        self.out_path = os.path.join(out_dir, f"{tag}.out")
        self.err_path = os.path.join(out_dir, f"{tag}.err")
        self.p = subprocess.Popen(
            args,
            stdout=open(self.out_path, "w"),
            stderr=open(self.err_path, "w"),
            env=env,
        )
        self.started = time.monotonic()

    def out(self):
        return open(self.out_path).read()

    def err(self):
        return open(self.err_path).read()

    def signal(self, sig):
        if self.p.poll() is None:
            self.p.send_signal(sig)

    def wait(self, guard_s=30):
        try:
            return self.p.wait(guard_s)
        except subprocess.TimeoutExpired:
            self.p.kill()
            raise AssertionError(f"{self.tag} did not exit within {guard_s} s")

    def stop(self):
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait()


class Ctx:
    def __init__(self, a):
        self.a = a
        self.out = a.out
        self.port = a.port
        self.zr = sdk(a.out, a.port)
        self.children = []

    def config(self, name, base="ros2-robot.json", **extra):
        """A link configuration for sot-bt: README's (examples/link/ros2-robot.json or
        ros2-controller.json, a peer connected to the router, listening on loopback only) on
        this run's router port."""
        with open(os.path.join(REPO, "examples", "link", base)) as f:
            c = json.load(f)
        c["connect"] = [f"tcp/127.0.0.1:{self.port}"]
        c.update(extra)
        p = os.path.join(self.out, name)
        with open(p, "w") as f:
            json.dump(c, f, indent=2)
        return p

    def spawn(self, args, tag):
        p = Proc(args, self.out, tag)
        self.children.append(p)
        return p

    def robot(self):
        """The robot the graph checks share: `sotbt serve`, started again if a failed check
        took it away."""
        r = getattr(self, "graph_serve", None)
        if r is None or r.p.poll() is not None:
            r = self.serve(f"graph-serve-{len(self.children)}")
            self.graph_serve = r
            wait_for(lambda: ours_listed(self.topics()), 30, "sotbt serve's topics")
        return r

    def serve(self, tag, *extra):
        return self.spawn(
            [self.a.sotbt, "serve", "--sim", "kinematic", "--config", self.config(f"{tag}.json"), *extra],
            tag,
        )

    def peer(self, role, tag, *extra):
        return self.spawn(
            [sys.executable, os.path.abspath(__file__), role, "--port", str(self.port), "--out", self.out, *extra],
            tag,
        )

    def topics(self, timeout=0.3):
        from zenoh_ros2_sdk.discovery import get_topic_names_and_types

        return dict(
            get_topic_names_and_types(
                domain_id=0, router_ip="127.0.0.1", router_port=self.port, timeout=timeout
            )
        )

    def cli(self, *args):
        exe = os.path.join(os.path.dirname(sys.executable), "zenoh-ros2")
        r = subprocess.run(
            [exe, "--router", f"127.0.0.1:{self.port}", "--no-daemon", "--timeout", "2", *args],
            capture_output=True,
            text=True,
            timeout=60,
        )
        return r.stdout

    def cli_until(self, args, wants, tries=5):
        out = ""
        for _ in range(tries):
            out = self.cli(*args)
            if all(w in out for w in wants):
                return out
        missing = [w for w in wants if w not in out]
        raise AssertionError(f"`zenoh-ros2 {' '.join(args)}` lacks {missing}:\n{out}")

    def raw_session(self):
        import zenoh

        c = zenoh.Config()
        c.insert_json5("mode", '"peer"')
        c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{self.port}"]))
        c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
        c.insert_json5("scouting/multicast/enabled", "false")
        return zenoh.open(c)


EXPECTED = {
    STATE: "sensor_msgs/msg/JointState",
    COMMAND: "std_msgs/msg/Float64MultiArray",
    STATUS: "std_msgs/msg/String",
}


def ours_listed(topics):
    return all(EXPECTED[t] in topics.get(t, []) for t in EXPECTED)


def check_graph(ctx):
    """The SDK's graph shows sot-bt's node, publishers and subscriptions, with their types."""
    robot = ctx.serve("graph-serve")
    ctx.graph_serve = robot
    t = wait_for(lambda: ours_listed(ctx.topics()), 30, "sotbt serve's topics in the SDK's topic list")
    since_start = time.monotonic() - robot.started
    # As a user types it: the SDK's own command line (whose one-shot discovery sometimes
    # answers before the router has told it everything: asked again, up to five times).
    ctx.cli_until(["topic", "list", "-t"], [f"{k} [{v}]" for k, v in EXPECTED.items()])
    ctx.cli_until(
        ["topic", "info", "-v", STATE],
        ["Publisher count: 1", "Node name: sotbt_robot", "Node namespace: /", "QoS: ::,1:,:,:,,"],
    )
    ctx.cli_until(["topic", "info", "-v", COMMAND], ["Subscription count: 1", "Node name: sotbt_robot"])
    # And sot-bt's own view of the graph (README, "When nothing arrives").
    g = subprocess.run(
        [ctx.a.sotbt, "ros-graph", "--config", ctx.config("graph-query.json", "ros2-controller.json")],
        capture_output=True, text=True, timeout=60,
    ).stdout
    for want in ["node /sotbt_robot", "topic /joint_states [sensor_msgs/msg/JointState] publishers=1"]:
        assert want in g, f"`sotbt ros-graph` lacks `{want}`:\n{g}"
    return f"3 topics with their types {since_start:.2f} s after `sotbt serve` started (last poll {t:.2f} s); topic info -v names the node sotbt_robot and QoS ::,1:,:,:,,"


def check_joint_states(ctx):
    """The SDK's JointState subscriber receives and decodes sot-bt's joint states, each with
    rmw_zenoh's attachment."""
    got = []
    sub = ctx.zr.ROS2Subscriber(
        topic=STATE,
        msg_type="sensor_msgs/msg/JointState",
        callback=got.append,
        router_ip="127.0.0.1",
        router_port=ctx.port,
    )
    # The same samples, raw: their attachments.
    z = ctx.raw_session()
    atts = {}
    lock = threading.Lock()

    def on(sample):
        a = sample.attachment
        with lock:
            atts.setdefault(str(sample.key_expr).split("/")[1], []).append(
                a.to_bytes() if a is not None else None
            )

    raw = z.declare_subscriber("0/**", on)
    try:
        wait_for(lambda: len(got) >= 200, 30, "200 joint states through the SDK")
        wait_for(lambda: len(atts.get("joint_states", [])) >= 200, 30, "200 raw joint states")
        wait_for(lambda: len(atts.get("sotbt", [])) >= 1, 30, "a link-status report")
    finally:
        sub.close()
        raw.undeclare()
        z.close()
    m = got[-1]
    assert list(m.name) == JOINTS, m.name
    assert len(m.position) == 7 and all(math.isfinite(v) for v in m.position), m.position
    assert all(abs(a - b) < 1e-9 for a, b in zip(m.position, Q0)), m.position
    stamps = [g.header.stamp.sec + g.header.stamp.nanosec * 1e-9 for g in got]
    assert all(b >= a for a, b in zip(stamps, stamps[1:])), "stamps go back"
    state = atts["joint_states"]
    assert all(a is not None and len(a) == 33 and a[16] == 16 for a in state), "an attachment is not rmw_zenoh's 33 bytes"
    seqs = [struct.unpack_from("<q", a)[0] for a in state]
    assert all(b > a for a, b in zip(seqs, seqs[1:])), "sequence numbers do not increase"
    # The joint states are sent as rmw_zenoh sends keep-last samples (dropped, not queued,
    # when the link is congested): a loaded machine leaves gaps, never a step back.
    gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
    gids = {a[17:] for a in state}
    status_gids = {a[17:] for a in atts["sotbt"] if a is not None}
    assert len(gids) == 1 and len(status_gids) == 1 and gids != status_gids, "GIDs not one per entity"
    return f"{len(got)} JointState decoded (names, 7 positions at q0, stamps in order); {len(state)} raw samples with 33-byte attachments, sequence numbers increasing from {seqs[0]} ({gaps} gaps), one GID per publisher"


def joint_state_tap(ctx):
    """Latest position and velocity of sot-bt's joint states, through the SDK."""
    latest = {}

    def on(m):
        latest["q"] = list(m.position)
        latest["v"] = list(m.velocity)
        latest["t"] = time.monotonic()

    sub = ctx.zr.ROS2Subscriber(
        topic=STATE,
        msg_type="sensor_msgs/msg/JointState",
        callback=on,
        router_ip="127.0.0.1",
        router_port=ctx.port,
    )
    return sub, latest


def check_sdk_commands_drive_serve(ctx):
    """A ROS 2 controller (the SDK's Float64MultiArray publisher) drives `sotbt serve`; killed,
    the robot's watchdog stops the robot and says so."""
    robot = ctx.robot()
    sub, latest = joint_state_tap(ctx)
    try:
        wait_for(lambda: "q" in latest, 30, "joint states through the SDK")
        q_before = latest["q"][0]
        peer = ctx.peer("peer-controller", "peer-controller", "--velocity", "0.2")
        wait_for(lambda: abs(latest["v"][0] - 0.2) < 1e-12, 30, "the commanded velocity in the joint states")
        wait_for(lambda: latest["q"][0] - q_before > 0.05, 30, "joint 1 moving")
        peer.signal(signal.SIGKILL)
        peer.wait()
        killed = time.monotonic()
        stopped = wait_for(lambda: latest["v"][0] == 0.0, 30, "zero velocity after the controller was killed")
        q_stop = latest["q"][0]
        time.sleep(0.3)
        drift = abs(latest["q"][0] - q_stop)
    finally:
        sub.close()
    assert drift < 1e-9, f"the robot moved {drift} rad after it stopped"
    wait_for(lambda: "watchdog" in robot.err(), 10, "the watchdog's message in serve's log")
    line = next(l for l in robot.err().splitlines() if "watchdog" in l)
    return f"joint 1 moved {latest['q'][0] - q_before:.3f} rad at 0.2 rad/s; SIGKILL of the SDK controller: zero velocity in the joint states {stopped * 1e3:.0f} ms later (poll), still after 0.3 s; serve said: {line.strip()}"


def check_tokens_withdrawn(ctx):
    """sot-bt's tokens leave the graph when it stops: on SIGTERM, and when it is killed."""
    robot = ctx.robot()
    robot.signal(signal.SIGTERM)
    code = robot.wait()
    assert code == 143, f"serve exited {code}"
    t_term = wait_for(lambda: not any(t in ctx.topics() for t in EXPECTED), 10, "tokens gone after SIGTERM")
    again = ctx.serve("killed-serve")
    wait_for(lambda: ours_listed(ctx.topics()), 30, "the second serve's topics")
    again.signal(signal.SIGKILL)
    again.wait()
    t_kill = wait_for(lambda: not any(t in ctx.topics() for t in EXPECTED), 10, "tokens gone after SIGKILL")
    return f"SIGTERM: exit 143, topics gone from the SDK's list within {t_term:.2f} s; SIGKILL: gone within {t_kill:.2f} s (the router withdraws a dead session's tokens)"


def check_sdk_robot_drives_run(ctx):
    """`sotbt run --robot zenoh` controls a ROS 2 robot made of the SDK's JointState publisher
    and Float64MultiArray subscriber: the framework example succeeds."""
    robot = ctx.peer("peer-robot", "peer-robot")
    return robot_runs_framework_example(ctx, robot, "run", graph=True)


CONTROLLER_ONLY = {
    "/gripper/command": "std_msgs/msg/Float64MultiArray",
    "/gripper/joint_states": "sensor_msgs/msg/JointState",
}


def robot_runs_framework_example(ctx, robot, tag, graph=False):
    wait_for(lambda: "publishing" in robot.out(), 60, "the robot's start")
    # Python's loop is not a real-time one: a looser stale limit than the 20 ms default.
    cfg = ctx.config(f"{tag}.json", "ros2-controller.json", joints=JOINTS, state_timeout_ms=150, connect_timeout_ms=30000)
    run = ctx.spawn(
        [ctx.a.sotbt, "run", "--robot", f"zenoh:{cfg}", "--duration", "60", "--out", os.path.join(ctx.out, tag)],
        tag,
    )
    seen = ""
    if graph:
        # The controller's own endpoints (the gripper's topics are its alone) in the SDK's
        # topic list, counted from the controller's start.
        wait_for(
            lambda: all(v in ctx.topics().get(k, []) for k, v in CONTROLLER_ONLY.items()),
            30,
            "sotbt run's topics in the SDK's topic list",
        )
        seen = f"; its gripper topics in the SDK's list {time.monotonic() - run.started:.2f} s after it started"
    code = run.wait(120)
    robot.signal(signal.SIGTERM)
    robot.wait()
    summary = run.out().strip().splitlines()[-1] if run.out().strip() else ""
    assert code == 0 and "status=SUCCESS" in summary, f"run exited {code}: {summary}\n{run.err()[-2000:]}"
    stats = robot.out().strip().splitlines()[-1]
    link = next((l for l in run.out().splitlines() if l.startswith("zenoh link")), "")
    goals = next((t for t in summary.split() if t.startswith("goals_reached=")), "")
    return f"exit 0, status=SUCCESS {goals}; the robot: {stats}; {link.strip()}{seen}"


def check_killed_robot_holds_controller(ctx):
    """The SDK robot killed under a running controller: the controller holds zero velocity,
    says why, and the reach it was doing fails ("the robot is not available"); from the first
    zero after the kill, every command is zero, the last one included."""
    robot = ctx.peer("peer-robot", "peer-robot-2")
    return killed_robot_holds(ctx, robot, "0/velocity_controller/commands/**")


def killed_robot_holds(ctx, robot, command_key):
    wait_for(lambda: "publishing" in robot.out(), 60, "the robot's start")
    # Python's loop stalls now and then (more than 150 ms, seen at its start): a limit it
    # keeps, so that the stop this check sees is the kill's.
    cfg = ctx.config("hold-ctrl.json", "ros2-controller.json", joints=JOINTS, state_timeout_ms=400, connect_timeout_ms=20000)
    tree = os.path.join(ctx.out, "slow.xml")
    with open(tree, "w") as f:
        f.write(
            '<root BTCPP_format="4"><BehaviorTree ID="T">'
            '<PositionBlocking name="Reach" target="0.5;0.2;0.4" gain="0.3" threshold="0.001"/>'
            "</BehaviorTree></root>"
        )
    z = ctx.raw_session()
    cmds = []
    # The commands as the network carries them (the last 7 doubles of the CDR).
    sub = z.declare_subscriber(
        command_key,
        lambda s: cmds.append((time.monotonic(), struct.unpack_from("<7d", bytes(s.payload.to_bytes())[-56:]))),
    )
    run = ctx.spawn([ctx.a.sotbt, "run", tree, "--robot", f"zenoh:{cfg}", "--duration", "60", "--out", os.path.join(ctx.out, "hold")], "hold-run")
    try:
        wait_for(lambda: any(any(abs(v) > 1e-6 for v in c[1]) for c in cmds), 60, "a moving command")
        time.sleep(1.0)
        # Still running at the kill: the stop it reports is the kill's.
        assert run.p.poll() is None, f"the run ended before the kill:\n{run.out()[-1500:]}"
        held_before = run.err().count("holds zero velocity")
        robot.signal(signal.SIGKILL)
        robot.wait()
        killed = time.monotonic()
        code = run.wait(60)
        time.sleep(0.2)
    finally:
        sub.undeclare()
        z.close()
    err, out = run.err(), run.out()
    held = [l for l in err.splitlines() if "holds zero velocity" in l]
    assert len(held) > held_before, f"the controller never said it holds zero after the kill:\n{err[-1500:]}"
    after = [c for t, c in cmds if t > killed]
    first_zero = next((i for i, c in enumerate(after) if all(v == 0.0 for v in c)), None)
    assert first_zero is not None, f"no zero command after the kill ({len(after)} commands)"
    assert all(all(v == 0.0 for v in c) for c in after[first_zero:]), "a non-zero command after the stop"
    summary = out.strip().splitlines()[-1] if out.strip() else ""
    assert code == 1 and "status=FAILURE" in summary and "stale_stops=1" in summary, f"exit {code}: {summary}"
    why = next((l for l in out.splitlines() if "not available" in l), "")
    assert why, f"the failure does not say the robot is unavailable:\n{out[-1500:]}"
    return f"{held[-1].strip()}; then {len(after) - first_zero} zero commands, the last one zero; {why.strip()}; exit 1"


def check_bench_via_router(ctx):
    """`sotbt bench --zenoh`: the round trip direct, between peers that met through the router
    (rmw_zenoh's deployment), and between clients of the router (every sample through it)."""
    lines = []
    for extra in ([], ["--via", f"tcp/127.0.0.1:{ctx.port}"], ["--via", f"tcp/127.0.0.1:{ctx.port}", "--client"]):
        r = subprocess.run([ctx.a.sotbt, "bench", "--zenoh", *extra], capture_output=True, text=True, timeout=120)
        line = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else ""
        assert r.returncode == 0 and "samples=2000" in line, f"bench {' '.join(extra)}: exit {r.returncode}: {line}\n{r.stderr[-1000:]}"
        lines.append(line)
    return "\n  " + "\n  ".join(lines)


def zenoh_echo(a):
    """A Zenoh peer on the router that puts every command's bytes straight back."""
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{a.port}"]))
    c.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
    c.insert_json5("scouting/multicast/enabled", "false")
    z = zenoh.open(c)
    pub = z.declare_publisher("echo/commands")
    z.declare_subscriber("probe/commands", lambda s: pub.put(bytes(s.payload.to_bytes())))
    print("publishing", flush=True)
    while True:
        time.sleep(1)


def check_router_round_trip(ctx):
    """The same round trip as `dds_round_trip`, with Python at both ends, over Zenoh alone:
    two peers that met through zenohd."""
    echo = ctx.peer("zenoh-echo", "zenoh-echo")
    wait_for(lambda: "publishing" in echo.out(), 60, "the Zenoh echo's start")
    z = ctx.raw_session()
    try:
        n, p50, p99 = round_trip(z, "probe/commands", "echo/commands", lambda b: struct.unpack_from("<d", b, 20)[0])
    finally:
        z.close()
    echo.stop()
    return f"zenoh-router-rtt samples={n} rtt_p50_us={p50:.1f} rtt_p99_us={p99:.1f} (Python ends)"


CHECKS = [
    check_graph,
    check_joint_states,
    check_sdk_commands_drive_serve,
    check_tokens_withdrawn,
    check_sdk_robot_drives_run,
    check_killed_robot_holds_controller,
    check_bench_via_router,
    check_router_round_trip,
]


class DdsCtx(Ctx):
    """The DDS checks' world: a Zenoh router hosting zenoh-plugin-ros2dds on a fresh port,
    and a DDS domain of their own."""

    def __init__(self, a, router_port, domain):
        self.a = a
        self.out = a.out
        self.port = router_port
        self.domain = domain
        self.children = []

    def config(self, name, base="ros2-robot.json", **extra):
        # zenoh-bridge-ros2dds's keys (sot-bt's default), through the router.
        return super().config(name, base, key_format="ros2dds", **extra)

    def dds_peer(self, role, tag, *extra):
        p = Proc(
            [sys.executable, os.path.abspath(__file__), role, "--out", self.out, *extra],
            self.out,
            tag,
            env=dds_env(self.domain),
        )
        self.children.append(p)
        return p


def check_dds_robot_drives_run(ctx):
    """`sotbt run --robot zenoh` controls a ROS 2 robot on DDS (Cyclone DDS: JointState on
    rt/joint_states, Float64MultiArray from rt/velocity_controller/commands, what a franka_ros2
    robot with a velocity forward-command controller puts on the wire) through
    zenoh-plugin-ros2dds: the framework example succeeds."""
    robot = ctx.dds_peer("dds-robot", "dds-robot")
    return robot_runs_framework_example(ctx, robot, "dds-run")


def check_dds_controller_drives_serve(ctx):
    """A ROS 2 controller on DDS drives `sotbt serve` through the plugin; killed, the robot's
    watchdog stops the robot, and the DDS side sees zero velocity."""
    robot = ctx.serve("dds-serve")
    wait_for(lambda: "serving" in robot.out(), 30, "sotbt serve's start")
    peer = ctx.dds_peer("dds-controller", "dds-controller", "--velocity", "0.2")
    wait_for(lambda: "v1=0.200" in peer.out(), 60, "the commanded velocity in the DDS side's joint states")
    seen = [l for l in peer.out().splitlines() if l.startswith("state")]
    q_first = float(seen[0].split("q1=")[1].split()[0])
    wait_for(lambda: float(peer.out().strip().splitlines()[-1].split("q1=")[1].split()[0]) - q_first > 0.05, 30, "joint 1 moving")
    peer.signal(signal.SIGKILL)
    peer.wait()
    wait_for(lambda: "watchdog" in robot.err(), 10, "the watchdog's message in serve's log")
    robot.signal(signal.SIGTERM)
    code = robot.wait()
    assert code == 143, f"serve exited {code}"
    line = next(l for l in robot.err().splitlines() if "watchdog" in l)
    end = robot.out().strip().splitlines()[-1]
    return f"joint 1 moved at 0.2 rad/s as the DDS side saw it; SIGKILL of the DDS controller: {line.strip()}; {end.split(' cycles')[0]} … {end.split('commands_')[1].split(' out_of_order')[0]}"


def check_dds_killed_robot_holds_controller(ctx):
    """The DDS robot killed under a running controller: as on rmw_zenoh, zero velocity, the
    reason, and the reach fails."""
    robot = ctx.dds_peer("dds-robot", "dds-robot-2")
    return killed_robot_holds(ctx, robot, "velocity_controller/commands")


def dds_echo(a):
    """A DDS node that answers each velocity command at once with a JointState whose
    velocities are the command's: the far end of the round trip through the bridge."""
    from cyclonedds.core import ReadCondition, SampleState, ViewState, InstanceState, WaitSet
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    Time, Header, JointState, _, Float64MultiArray = dds_types()
    dp = dds_participant()
    w = DataWriter(dp, Topic(dp, "rt/joint_states", JointState), qos=dds_qos())
    r = DataReader(dp, Topic(dp, "rt/velocity_controller/commands", Float64MultiArray), qos=dds_qos())
    info = dds_announce(dp, "dds_echo", [r], [w])  # noqa: F841 - kept alive
    ws = WaitSet(dp)
    ws.attach(ReadCondition(r, SampleState.Any | ViewState.Any | InstanceState.Any))
    print("publishing", flush=True)
    while True:
        ws.wait(duration(seconds=1))
        for m in r.take(N=100):
            t = time.time()
            w.write(JointState(Header(Time(int(t), int((t % 1) * 1e9)), ""), JOINTS, list(Q0), list(m.data), []))


def float64_multi_array_cdr(values):
    """A std_msgs/Float64MultiArray with no layout, as CDR (little-endian, with its header)."""
    body = struct.pack("<III", 0, 0, len(values))
    body += b"\0" * (-len(body) % 8)
    return b"\x00\x01\x00\x00" + body + struct.pack(f"<{len(values)}d", *values)


def round_trip(z, pub_key, sub_key, decode, n=500):
    """Median and p99 (µs) of `n` round trips: a Float64MultiArray with a value unique to
    the trip put on `pub_key`, until a sample on `sub_key` whose `decode` gives that value."""
    back = {}
    cv = threading.Condition()

    def on(sample):
        v = decode(bytes(sample.payload.to_bytes()))
        with cv:
            back[v] = time.monotonic()
            cv.notify_all()

    sub = z.declare_subscriber(sub_key, on)
    pub = z.declare_publisher(pub_key)
    rtts = []
    try:
        # A bridge routes once it has seen both sides: wait for the first answer.
        t0 = time.monotonic()
        while not back:
            pub.put(float64_multi_array_cdr([-1.0] + [0.0] * 6))
            time.sleep(0.05)
            assert time.monotonic() - t0 < 60, "no answer"
        for i in range(n):
            v = 1e-6 * (i + 1)
            sent = time.monotonic()
            pub.put(float64_multi_array_cdr([v] + [0.0] * 6))
            with cv:
                cv.wait_for(lambda: v in back, timeout=2)
            assert v in back, f"round trip {i}: no answer within 2 s"
            rtts.append((back[v] - sent) * 1e6)
            time.sleep(0.002)
    finally:
        pub.undeclare()
        sub.undeclare()
    rtts.sort()
    return len(rtts), rtts[len(rtts) // 2], rtts[int(len(rtts) * 0.99)]


def check_dds_round_trip(ctx):
    """The round trip through the bridge: a command put on Zenoh (sot-bt's keys) to a DDS node
    that answers at once, until its JointState is back on Zenoh. Python at both ends: compare
    it with `router_round_trip`, the same harness over Zenoh alone."""
    _, _, JointState, _, _ = dds_types()
    echo = ctx.dds_peer("dds-echo", "dds-echo")
    wait_for(lambda: "publishing" in echo.out(), 60, "the DDS echo's start")
    z = ctx.raw_session()
    try:
        n, p50, p99 = round_trip(
            z, "velocity_controller/commands", "joint_states",
            lambda b: JointState.deserialize(b).velocity[0],
        )
    finally:
        z.close()
    return f"dds-bridge-rtt samples={n} rtt_p50_us={p50:.1f} rtt_p99_us={p99:.1f} (Python ends)"

DDS_CHECKS = [
    check_dds_robot_drives_run,
    check_dds_controller_drives_serve,
    check_dds_killed_robot_holds_controller,
    check_dds_round_trip,
]


def peer_robot(a):
    """A ROS 2 robot on rmw_zenoh, written with the SDK: integrates the velocity commands it
    receives and publishes its joint states at about 500 Hz."""
    zr = sdk(a.out, a.port)
    Header = zr.get_message_class("std_msgs/msg/Header")
    Time = zr.get_message_class("builtin_interfaces/msg/Time")
    import numpy as np

    qdot = [0.0] * 7
    got = [0]

    def on_cmd(m):
        if len(m.data) == 7:
            qdot[:] = list(m.data)
            got[0] += 1

    sub = zr.ROS2Subscriber(topic=COMMAND, msg_type="std_msgs/msg/Float64MultiArray", callback=on_cmd, router_ip="127.0.0.1", router_port=a.port, node_name="sdk_robot")
    pub = zr.ROS2Publisher(topic=STATE, msg_type="sensor_msgs/msg/JointState", router_ip="127.0.0.1", router_port=a.port, node_name="sdk_robot")
    q = list(Q0)
    stop = [False]
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__(0, True))
    print("publishing", flush=True)
    last = time.monotonic()
    sent = 0
    while not stop[0]:
        now = time.monotonic()
        dt = now - last
        last = now
        v = list(qdot)
        q = [x + w * dt for x, w in zip(q, v)]
        t = time.time()
        pub.publish(
            header=Header(stamp=Time(sec=int(t), nanosec=int((t % 1) * 1e9)), frame_id=""),
            name=JOINTS,
            position=np.array(q),
            velocity=np.array(v),
            effort=np.array([], dtype=np.float64),
        )
        sent += 1
        time.sleep(0.002)
    print(f"states_sent={sent} commands_received={got[0]} q1={q[0]:.4f}", flush=True)
    pub.close()
    sub.close()


def peer_controller(a):
    """A ROS 2 velocity controller written with the SDK: joint 1 at --velocity, 200 Hz."""
    zr = sdk(a.out, a.port)
    pub = zr.ROS2Publisher(topic=COMMAND, msg_type="std_msgs/msg/Float64MultiArray", router_ip="127.0.0.1", router_port=a.port, node_name="sdk_controller")
    Layout = zr.get_message_class("std_msgs/msg/MultiArrayLayout")
    import numpy as np

    print("publishing", flush=True)
    while True:
        pub.publish(layout=Layout(dim=[], data_offset=0), data=np.array([a.velocity] + [0.0] * 6))
        time.sleep(0.005)


# ---- The DDS side: what a ROS 2 node on rmw_cyclonedds puts on the wire, written with the
# Python binding of Cyclone DDS (PyPI `cyclonedds`), reached through zenoh-plugin-ros2dds.

def dds_types():
    """ROS 2's types as DDS sees them (the names rosidl gives them, final extensibility,
    plain CDR), for the Cyclone DDS binding."""
    from dataclasses import dataclass

    import cyclonedds.idl.annotations as annotate
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import float64, int32, sequence, uint32

    @dataclass
    @annotate.final
    class Time(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
        sec: int32
        nanosec: uint32

    @dataclass
    @annotate.final
    class Header(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
        stamp: Time
        frame_id: str

    @dataclass
    @annotate.final
    class JointState(IdlStruct, typename="sensor_msgs::msg::dds_::JointState_"):
        header: Header
        name: sequence[str]
        position: sequence[float64]
        velocity: sequence[float64]
        effort: sequence[float64]

    @dataclass
    @annotate.final
    class MultiArrayDimension(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayDimension_"):
        label: str
        size: uint32
        stride: uint32

    @dataclass
    @annotate.final
    class MultiArrayLayout(IdlStruct, typename="std_msgs::msg::dds_::MultiArrayLayout_"):
        dim: sequence[MultiArrayDimension]
        data_offset: uint32

    @dataclass
    @annotate.final
    class Float64MultiArray(IdlStruct, typename="std_msgs::msg::dds_::Float64MultiArray_"):
        layout: MultiArrayLayout
        data: sequence[float64]

    return Time, Header, JointState, MultiArrayLayout, Float64MultiArray


def dds_env(domain):
    """Cyclone DDS with unicast discovery on this host only (no multicast), as
    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST makes rmw_cyclonedds (and the plugin) do."""
    env = dict(os.environ)
    env["CYCLONEDDS_URI"] = (
        "<CycloneDDS><Domain><General><AllowMulticast>false</AllowMulticast></General><Discovery>"
        "<ParticipantIndex>auto</ParticipantIndex><MaxAutoParticipantIndex>32</MaxAutoParticipantIndex>"
        "<Peers><Peer address=\"localhost\"/></Peers></Discovery></Domain></CycloneDDS>"
    )
    env["SOTBT_DDS_DOMAIN"] = str(domain)
    # zenoh-plugin-ros2dds reads ros_discovery_info's Gid as the distribution has it (16 bytes
    # since Iron).
    env["ROS_DISTRO"] = "jazzy"
    return env


def dds_announce(dp, node, readers, writers):
    """What rmw_cyclonedds publishes for every ROS 2 node: the node's readers and writers
    (by their DDS GUIDs) on `ros_discovery_info`, rmw_dds_common's ParticipantEntitiesInfo
    (the Gid of Iron and later: 16 bytes). zenoh-plugin-ros2dds routes the topics of a ROS 2
    node only; a bare DDS participant stays unrouted. Returns the writer, to keep it alive."""
    from dataclasses import dataclass

    import cyclonedds.idl.annotations as annotate
    from cyclonedds.core import Policy, Qos
    from cyclonedds.idl import IdlStruct
    from cyclonedds.idl.types import array, sequence, uint8
    from cyclonedds.pub import DataWriter
    from cyclonedds.topic import Topic
    from cyclonedds.util import duration

    @dataclass
    @annotate.final
    class Gid(IdlStruct, typename="rmw_dds_common::msg::dds_::Gid_"):
        data: array[uint8, 16]

    @dataclass
    @annotate.final
    class NodeEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::NodeEntitiesInfo_"):
        node_namespace: str
        node_name: str
        reader_gid_seq: sequence[Gid]
        writer_gid_seq: sequence[Gid]

    @dataclass
    @annotate.final
    class ParticipantEntitiesInfo(IdlStruct, typename="rmw_dds_common::msg::dds_::ParticipantEntitiesInfo_"):
        gid: Gid
        node_entities_info_seq: sequence[NodeEntitiesInfo]

    def gid(entity):
        return Gid(list(entity.guid.bytes))

    qos = Qos(
        Policy.Reliability.Reliable(duration(seconds=1)),
        Policy.Durability.TransientLocal,
        Policy.History.KeepLast(1),
    )
    w = DataWriter(dp, Topic(dp, "ros_discovery_info", ParticipantEntitiesInfo), qos=qos)
    w.write(
        ParticipantEntitiesInfo(
            gid(dp),
            [NodeEntitiesInfo("/", node, [gid(r) for r in readers], [gid(x) for x in writers])],
        )
    )
    return w


def dds_participant():
    from cyclonedds.domain import DomainParticipant

    return DomainParticipant(int(os.environ.get("SOTBT_DDS_DOMAIN", "0")))


def dds_qos():
    from cyclonedds.core import Policy, Qos
    from cyclonedds.util import duration

    # rclcpp's default: reliable, volatile, keep last 10.
    return Qos(Policy.Reliability.Reliable(duration(seconds=1)), Policy.Durability.Volatile, Policy.History.KeepLast(10))


def dds_robot(a):
    """A ROS 2 robot on DDS: JointState out on rt/joint_states at about 500 Hz, velocity
    commands in on rt/velocity_controller/commands, integrated."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    Time, Header, JointState, _, Float64MultiArray = dds_types()
    dp = dds_participant()
    w = DataWriter(dp, Topic(dp, "rt/joint_states", JointState), qos=dds_qos())
    r = DataReader(dp, Topic(dp, "rt/velocity_controller/commands", Float64MultiArray), qos=dds_qos())
    info = dds_announce(dp, "dds_robot", [r], [w])  # noqa: F841 - kept alive
    q = list(Q0)
    qdot = [0.0] * 7
    got = 0
    stop = [False]
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__(0, True))
    print("publishing", flush=True)
    last = time.monotonic()
    sent = 0
    while not stop[0]:
        for m in r.take(N=100):
            if len(m.data) == 7:
                qdot = list(m.data)
                got += 1
        now = time.monotonic()
        dt, last = now - last, now
        q = [x + v * dt for x, v in zip(q, qdot)]
        t = time.time()
        w.write(JointState(Header(Time(int(t), int((t % 1) * 1e9)), ""), JOINTS, q, list(qdot), []))
        sent += 1
        time.sleep(0.002)
    print(f"states_sent={sent} commands_received={got} q1={q[0]:.4f}", flush=True)


def dds_controller(a):
    """A ROS 2 velocity controller on DDS: joint 1 at --velocity, 200 Hz, on
    rt/velocity_controller/commands; it also reads rt/joint_states and prints the latest."""
    from cyclonedds.pub import DataWriter
    from cyclonedds.sub import DataReader
    from cyclonedds.topic import Topic

    _, _, JointState, Layout, Float64MultiArray = dds_types()
    dp = dds_participant()
    w = DataWriter(dp, Topic(dp, "rt/velocity_controller/commands", Float64MultiArray), qos=dds_qos())
    r = DataReader(dp, Topic(dp, "rt/joint_states", JointState), qos=dds_qos())
    info = dds_announce(dp, "dds_controller", [r], [w])  # noqa: F841 - kept alive
    print("publishing", flush=True)
    n = 0
    while True:
        w.write(Float64MultiArray(Layout([], 0), [a.velocity] + [0.0] * 6))
        for m in r.take(N=100):
            n += 1
            if n % 50 == 0:
                print(f"state q1={m.position[0]:.5f} v1={m.velocity[0]:.3f}", flush=True)
        time.sleep(0.005)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("role", nargs="?", default="checks", choices=["checks", "peer-robot", "peer-controller", "dds-robot", "dds-controller", "dds-echo", "zenoh-echo"])
    ap.add_argument("--sotbt")
    ap.add_argument("--zenohd")
    ap.add_argument("--ros2dds-router", help="with it, the DDS checks too (zenoh-plugin-ros2dds and Cyclone DDS)")
    ap.add_argument("--out", default="out/ros2-interop")
    ap.add_argument("--port", type=int)
    ap.add_argument("--velocity", type=float, default=0.2)
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    if a.role == "peer-robot":
        return peer_robot(a)
    if a.role == "peer-controller":
        return peer_controller(a)
    if a.role == "dds-robot":
        return dds_robot(a)
    if a.role == "dds-controller":
        return dds_controller(a)
    if a.role == "dds-echo":
        return dds_echo(a)
    if a.role == "zenoh-echo":
        return zenoh_echo(a)
    a.out = os.path.abspath(a.out)
    a.port = free_port()
    router = Proc([a.zenohd, "-l", f"tcp/127.0.0.1:{a.port}", "--no-multicast-scouting"], a.out, "zenohd")
    time.sleep(0.5)
    try:
        failed = run_checks(Ctx(a), CHECKS, "rmw_zenoh", a.out)
    finally:
        router.stop()
    if a.ros2dds_router:
        failed += run_dds(a)
    return failed


def run_checks(ctx, checks, label, out):
    """Runs `checks` in turn, one PASS or FAIL line each and a summary; the number failed."""
    failed = 0
    try:
        for check in checks:
            name = check.__name__[len("check_"):]
            try:
                print(f"PASS {name}: {check(ctx)}", flush=True)
            except Exception as e:  # noqa: BLE001 - a failed check is reported, the next one runs
                failed += 1
                print(f"FAIL {name}: {type(e).__name__}: {e}", flush=True)
                # The next check starts with no process of this one left over.
                for c in ctx.children:
                    c.stop()
                ctx.children.clear()
    finally:
        for c in ctx.children:
            c.stop()
    print(f"ros2-interop {label}: {len(checks) - failed} passed, {failed} failed (logs in {out})")
    return failed


def run_dds(a):
    port = free_port()
    # A domain of the checks' own, so that other DDS traffic on this machine stays apart.
    domain = 100 + os.getpid() % 100
    router = Proc(
        [a.ros2dds_router, "--listen", f"tcp/127.0.0.1:{port}", "--domain", str(domain)],
        a.out,
        "ros2dds-router",
        env=dds_env(domain),
    )
    try:
        try:
            wait_for(lambda: "listening" in router.out(), 30, "the ros2dds router's start")
        except AssertionError as e:
            # No check ran: all of them count as failed, none as passed.
            print(f"FAIL dds: {e}\n{router.err()[-1500:]}", flush=True)
            print(f"ros2-interop dds: 0 passed, {len(DDS_CHECKS)} failed (logs in {a.out})")
            return len(DDS_CHECKS)
        failed = run_checks(DdsCtx(a, port, domain), DDS_CHECKS, "dds", a.out)
    finally:
        router.stop()
    return failed


if __name__ == "__main__":
    sys.exit(main())
