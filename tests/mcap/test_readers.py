"""A recorded run (`sotbt run --mcap`) read by tools we did not write: the `mcap` and
`mcap-ros2-support` packages decode every message of every channel, `rosbags` opens it as a
ROS 2 bag and deserialises every ROS-typed message, and their values equal the run's
errors.csv. A run killed with SIGKILL leaves a file that still reads up to the cut.

Run by scripts/mcap-tests (it builds sotbt and pins the readers); SOTBT names the binary.
"""

import csv
import json
import os
import signal
import subprocess
import time
from collections import Counter
from pathlib import Path

import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message
from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory
from rosbags.highlevel import AnyReader

SOTBT = os.environ.get("SOTBT", "target/release/sotbt")
TOPICS = {
    "/robot_description", "/tf", "/joint_states", "/joint_commands", "/cube/pose",
    "/cube/estimate", "/sot/tasks", "/bt/tree", "/bt/transitions", "/scene",
}


class JsonDecoders(McapDecoderFactory):
    """The JSON channels: schemaless JSON, as MCAP allows."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    mcap = out / "run.mcap"
    p = subprocess.run(
        # The paper's task: the file the "done when" names.
        [SOTBT, "run", "--sim", "physics", "examples/pick-place-push/tree.xml", "--out", str(out),
         "--mcap", str(mcap)],
        capture_output=True, text=True, timeout=600,
    )
    assert p.returncode == 0, p.stdout + p.stderr
    return out


def csv_rows(out):
    with open(out / "errors.csv", newline="") as f:
        return [(float(r["t"]), r["task"], float(r["error"])) for r in csv.DictReader(f) if r["error"]]


def test_mcap_decodes_every_message_of_every_channel(run):
    counts = Counter()
    tasks = {}
    with open(run / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2DecoderFactory(), JsonDecoders()])
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            counts[channel.topic] += 1
            if channel.topic == "/sot/tasks":
                tasks[message.log_time] = decoded
            elif channel.topic == "/joint_states":
                assert list(decoded.name) == [f"panda_joint{i}" for i in range(1, 8)]
                assert len(decoded.position) == 7
            elif channel.topic == "/tf":
                assert {t.child_frame_id for t in decoded.transforms} >= {"panda_link0", "panda_hand", "panda_tcp"}
            elif channel.topic == "/cube/estimate":
                assert decoded.header.frame_id == "world"
                assert len(decoded.pose.covariance) == 36
            elif channel.topic == "/scene":
                assert all(m.header.frame_id == "world" for m in decoded.markers)
    assert set(counts) == TOPICS, counts
    assert counts == Counter({summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()})
    # Every ‖e‖ sample of errors.csv is in /sot/tasks, at its time, for its task.
    rows = csv_rows(run)
    assert len(rows) > 100
    for t, task, e in rows:
        near = [v for ns, v in tasks.items() if abs(ns * 1e-9 - t) < 1e-6]
        assert len(near) == 1, (t, task)
        match = [k for k in near[0]["tasks"] if k["name"] == task]
        assert match and abs(match[0]["error"] - e) <= 5e-7, (t, task, e, match)


def test_rosbags_reads_it_as_a_ros2_bag(run):
    counts = Counter()
    errors = {}
    with AnyReader([run / "run.mcap"]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/tf"] == "tf2_msgs/msg/TFMessage"
        assert types["/joint_states"] == "sensor_msgs/msg/JointState"
        assert types["/cube/estimate"] == "geometry_msgs/msg/PoseWithCovarianceStamped"
        assert types["/scene"] == "visualization_msgs/msg/MarkerArray"
        for conn, stamp, raw in reader.messages():
            counts[conn.topic] += 1
            if conn.msgtype == "__schemaless__":
                v = json.loads(raw)  # the JSON channels come through as bytes
                if conn.topic == "/sot/tasks":
                    for k in v["tasks"]:
                        errors[(round(v["t"], 6), k["name"])] = k["error"]
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == "/joint_states":
                assert msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec == stamp
    assert set(counts) == TOPICS, counts
    for t, task, e in csv_rows(run):
        assert abs(errors[(round(t, 6), task)] - e) <= 5e-7, (t, task)


def test_a_killed_run_still_reads(tmp_path):
    mcap = tmp_path / "killed.mcap"
    # Paced to the wall clock, so that it is surely mid-run when killed.
    p = subprocess.Popen(
        [SOTBT, "run", "--sim", "physics", "--realtime", "--duration", "30", "--out", str(tmp_path),
         "--mcap", str(mcap)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        # Wait for two seconds of run time in closed chunks (the file grows chunk by chunk).
        while time.monotonic() < deadline and (not mcap.exists() or mcap.stat().st_size < 150_000):
            time.sleep(0.1)
        assert p.poll() is None, "the run ended before it could be killed"
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait()
    counts = Counter()
    last = 0
    with open(mcap, "rb") as f:
        try:
            for record in StreamReader(f, skip_magic=False).records:
                if isinstance(record, Message):
                    counts[record.channel_id] += 1
                    last = max(last, record.log_time)
        except Exception as e:  # the cut: a record or chunk left half written
            print("the stream ends with:", type(e).__name__, e)
    assert sum(counts.values()) > 100, counts
    assert last > 1e9, f"{last} ns of run time survived"
    # The page still comes out of it, saying the file ends early.
    html = tmp_path / "killed.html"
    r = subprocess.run([SOTBT, "replay", str(mcap), "--html", str(html)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "ends early" in r.stderr
    assert html.stat().st_size > 10_000
