"""The bridge from Python: the paper's framework example, run and stepped."""

import pytest

import sot_bt


def test_the_framework_example_runs_from_python():
    r = sot_bt.Session().run(max_time=60)
    assert r["status"] == "SUCCESS" and r["end"] == "completed"
    assert r["solve_failures"] == 0
    labels = [[t["label"] for t in p["tasks"]] for p in r["phases"]]
    assert labels[0] == ["Avoid Table", "Avoid Wall", "Go to Point1"]
    assert labels[1] == ["Avoid Table", "Follow Line", "Go to Point2"]
    assert labels[-1] == []
    assert all(g["reached"] for g in r["goals"].values()) and len(r["goals"]) == 2
    assert r["errors"] and all(len(e) == 3 for e in r["errors"])


def test_the_physics_world_runs_it_too():
    r = sot_bt.Session(physics=True, seed=3).run(max_time=60)
    assert r["status"] == "SUCCESS" and r["solve_failures"] == 0


def test_a_session_can_be_stepped():
    s = sot_bt.Session()
    q0 = s.q
    dt, status, t = 1e-3, "RUNNING", 0.0
    for k in range(60_000):
        if k % 10 == 0:
            status = s.tick(t)
            if status != "RUNNING":
                break
        s.control_cycle(t, dt)
        t += dt
    assert status == "SUCCESS"
    assert max(abs(a - b) for a, b in zip(s.q, q0)) > 0.05


def test_bad_trees_and_arguments_are_errors():
    from sot_bt import bt

    # file:line:column, the file being "<python>" for text from Python.
    with pytest.raises(bt.BtError, match=r"<python>:1:\d+: Error parsing the XML"):
        sot_bt.Session(xml='<root BTCPP_format="4"><BehaviorTree ID="M"><Sequence></root>')
    with pytest.raises(ValueError, match="7 joints"):
        sot_bt.Session(q0=[0.0, 0.0])
    with pytest.raises(ValueError):
        sot_bt.Session().run(dt=0.0)


def test_the_papers_experiment_from_python():
    rows = sot_bt.experiment("robustness", trials=2, seed=1)
    assert len(rows) == 2
    for r in rows:
        assert r["protocol"] == "robustness" and r["outcome"] in ("success", "failure")
        assert isinstance(r["duration_s"], float) and r["duration_s"] > 0
    again = sot_bt.experiment("robustness", trials=2, seed=1, jobs=2)
    keep = ("position", "seed", "outcome", "cube_end_x", "cube_end_y")
    assert [{k: r[k] for k in keep} for r in rows] == [{k: r[k] for k in keep} for r in again]
    with pytest.raises(ValueError, match="protocol"):
        sot_bt.experiment("sideways")


def test_a_run_recorded_as_mcap_from_python(tmp_path):
    s = sot_bt.Session(physics=True)
    path = tmp_path / "run.mcap"
    r = s.run(max_time=10.0, mcap=path)
    assert r["status"] == "SUCCESS"
    data = path.read_bytes()
    assert data.startswith(b"\x89MCAP0\r\n") and data.endswith(b"\x89MCAP0\r\n")
    # Every control-sample topic, as `sotbt run --mcap` writes it.
    for topic in (b"/tf", b"/joint_states", b"/cube/pose", b"/sot/tasks", b"/bt/transitions", b"/scene"):
        assert topic in data, topic
