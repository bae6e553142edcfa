"""MuJoCo on the physics world's own model, timed beside it (run by scripts/bench-vs-mujoco).

The model comes from the project's files, not from a copy of their numbers: the Panda from
robots/panda/panda.urdf (MuJoCo reads its capsules, boxes and the fingers' mimic joint), the
table, the ramp wedge and the cube from the embedded scene (robots/sim/scene.json), built as
robots/sim/src/world.rs builds them. The arm has position servos capped at its torque limits
and the fingers a servo capped at the gripper's force; contacts as in the physics world's
collision groups (the robot touches the table, the ramp and the cube, never itself).

Two cases, 10,000 steps of 1 ms each, every step timed:
- resting: the arm swings around its start pose, the cube lies on the table;
- held: the arm starts where the physics world first held the cube (joints and cube pose from
  `sotbt bench --sim`), the fingers close on it at the gripper's force, then the arm moves a
  little while holding it.

usage: bench_vs_mujoco.py URDF SCENE_JSON HELD_Q HELD_CUBE OURS_REST_US OURS_HELD_US
"""
import json
import math
import os
import statistics
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

import mujoco
import numpy as np

ROBOT, ENV, CUBE = 1, 2, 4


def groups(member, touches):
    # MuJoCo's rule: two geoms collide if (contype1 & conaffinity2) or (contype2 & conaffinity1).
    # One bit per group and the affinity of what it touches gives the physics world's groups.
    return {"contype": str(member), "conaffinity": str(touches)}


def ramp_points(scene):
    t, r = scene["table"], scene["ramp"]
    ang = math.radians(r["angle_deg"])
    d = (math.cos(math.radians(r["direction_deg"])), math.sin(math.radians(r["direction_deg"])))
    h = r["length"] * math.tan(ang)
    z0 = t["top_z"] - r["sink"]
    w = r["width"] / 2
    back = r["sink"] / math.tan(ang)
    pts = []
    for s, z in [(0.0, z0), (r["length"], t["top_z"] + h),
                 (r["length"] + r["platform_length"], t["top_z"] + h),
                 (r["length"] + r["platform_length"], z0)]:
        for c in (-w, w):
            x = r["foot"][0] + s * d[0] - c * d[1] - back * d[0]
            y = r["foot"][1] + s * d[1] + c * d[0] - back * d[1]
            pts.append((x, y, z))
    return pts


def build(urdf, scene, out_dir):
    base = mujoco.MjModel.from_xml_path(urdf)
    raw = os.path.join(out_dir, "panda.xml")
    mujoco.mj_saveLastXML(raw, base)
    root = ET.parse(raw).getroot()
    ph = scene["physics"]
    ET.SubElement(root, "option", timestep=str(ph["dt"]), gravity=f"0 0 {ph['gravity']}",
                  integrator="implicitfast", cone="pyramidal")
    world = root.find("worldbody")
    for g in world.iter("geom"):
        g.attrib.update(groups(ROBOT, ENV | CUBE))
    # The base link fused into the world body stands on the table: it touches nothing.
    for g in world.findall("geom"):
        g.attrib.update(groups(0, 0))
    pad = str(scene["gripper"]["pad_friction"])
    for body in world.iter("body"):
        if body.get("name") in ("panda_leftfinger", "panda_rightfinger"):
            for g in body.findall("geom"):
                g.set("friction", f"{pad} 0.005 0.0001")
                g.set("condim", "4")
    t = scene["table"]
    thick = 0.05
    ET.SubElement(world, "geom", name="table", type="box",
                  pos=f"{t['center'][0]} {t['center'][1]} {t['top_z'] - thick / 2}",
                  size=f"{t['size'][0] / 2} {t['size'][1] / 2} {thick / 2}",
                  friction=f"{t['friction']} 0.005 0.0001", **groups(ENV, ROBOT | CUBE))
    asset = root.find("asset")
    if asset is None:
        asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "mesh", name="ramp",
                  vertex=" ".join(f"{v:.6f}" for p in ramp_points(scene) for v in p))
    ET.SubElement(world, "geom", name="ramp", type="mesh", mesh="ramp",
                  friction=f"{scene['ramp']['friction']} 0.005 0.0001",
                  **groups(ENV, ROBOT | CUBE))
    c = scene["cube"]
    hs = c["size"] / 2
    body = ET.SubElement(world, "body", name="cube",
                         pos=f"{c['start'][0]} {c['start'][1]} {t['top_z'] + hs}",
                         euler=f"0 0 {c['start'][2]}")
    ET.SubElement(body, "freejoint", name="cube")
    ET.SubElement(body, "geom", name="cube", type="box", size=f"{hs} {hs} {hs}",
                  mass=str(c["mass"]), friction=f"{c['friction']} 0.005 0.0001",
                  **groups(CUBE, ROBOT | ENV | CUBE))
    act = root.find("actuator")
    if act is None:
        act = ET.SubElement(root, "actuator")
    scale = scene["robot"]["torque_scale"]
    for i, limit in enumerate([87, 87, 87, 87, 12, 12, 12], start=1):
        big = limit > 20
        ET.SubElement(act, "position", name=f"joint{i}", joint=f"panda_joint{i}",
                      kp="4500" if big else "2000", kv="450" if big else "200",
                      forcelimited="true", forcerange=f"{-limit * scale} {limit * scale}")
    force = scene["gripper"]["force"]
    ET.SubElement(act, "position", name="fingers", joint="panda_finger_joint1", kp="2000",
                  kv="20", forcelimited="true", forcerange=f"{-force} {force}",
                  ctrllimited="true", ctrlrange="0 0.04")
    path = os.path.join(out_dir, "panda_scene.xml")
    ET.ElementTree(root).write(path)
    return mujoco.MjModel.from_xml_path(path)


def timed_steps(m, d, n, control):
    times = []
    for k in range(n):
        control(k * m.opt.timestep)
        t0 = time.perf_counter_ns()
        mujoco.mj_step(m, d)
        times.append((time.perf_counter_ns() - t0) / 1000.0)
    times.sort()
    return statistics.median(times), times[int(0.99 * (len(times) - 1))]


def main():
    urdf, scene_path, held_q, held_cube, ours_rest, ours_held = sys.argv[1:7]
    # rapier's cost on the same colliders without the arm's dynamics (sim-floor), if given
    floors = dict(zip(("resting", "held"), sys.argv[7:9]))
    scene = json.load(open(scene_path))
    with tempfile.TemporaryDirectory() as tmp:
        m = build(urdf, scene, tmp)
    arm = [m.joint(f"panda_joint{i}").qposadr[0] for i in range(1, 8)]
    finger = [m.joint(f"panda_finger_joint{i}").qposadr[0] for i in (1, 2)]
    cube = m.joint("cube").qposadr[0]
    print(f"# model: nq {m.nq} nv {m.nv} ngeom {m.ngeom} nu {m.nu}; mujoco {mujoco.__version__}")

    # Resting: the arm swings ±0.2 rad around q0 (well clear of the table), the cube lies.
    d = mujoco.MjData(m)
    q0 = scene["robot"]["q0"]
    for a, q in zip(arm, q0):
        d.qpos[a] = q
    d.qpos[finger[0]] = d.qpos[finger[1]] = 0.04
    mujoco.mj_forward(m, d)

    def swing(t, centre=q0, amp=0.2):
        for i, q in enumerate(centre):
            d.ctrl[i] = q + amp * math.sin(2 * math.pi * (t / 2.0 + i / 7))
        d.ctrl[7] = 0.04

    for k in range(200):
        swing(k * 1e-3)
        mujoco.mj_step(m, d)
    rest = timed_steps(m, d, 10_000, swing)
    rest_contacts = d.ncon

    # Held: the arm where the physics world first held the cube, the cube where it was.
    d = mujoco.MjData(m)
    hq = [float(v) for v in held_q.split(",")]
    x, y, z, yaw = (float(v) for v in held_cube.split(","))
    for a, q in zip(arm, hq):
        d.qpos[a] = q
    d.qpos[finger[0]] = d.qpos[finger[1]] = 0.04
    d.qpos[cube:cube + 3] = [x, y, z]
    d.qpos[cube + 3:cube + 7] = [math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    mujoco.mj_forward(m, d)

    def hold(t, amp=0.05):
        for i, q in enumerate(hq):
            d.ctrl[i] = q + (amp * math.sin(2 * math.pi * t / 2.0) if t > 0 else 0.0)
        d.ctrl[7] = 0.0

    for _ in range(500):  # close the fingers and settle
        hold(0.0)
        mujoco.mj_step(m, d)
    start = d.qpos[cube:cube + 3].copy()
    held = timed_steps(m, d, 10_000, hold)
    pads = sum(
        1 for i in range(d.ncon)
        if "finger" in (m.body(m.geom_bodyid[d.contact[i].geom1]).name
                        + m.body(m.geom_bodyid[d.contact[i].geom2]).name)
    )
    moved = float(np.linalg.norm(d.qpos[cube:cube + 3] - start))
    print(f"# resting: {rest_contacts} contacts at the end; held: {d.ncon} contacts, {pads} with "
          f"the fingers, the cube moved {moved * 1000:.1f} mm over the 10 s")
    for case, ours, (med, p99) in [("resting", ours_rest, rest), ("held", ours_held, held)]:
        ours = float(ours)
        print(f"mujoco-ratio case={case} physics_us={ours:.2f} mujoco_us={med:.2f} "
              f"mujoco_p99_us={p99:.2f} ratio={ours / med:.2f}")
    for case, (med, _) in [("resting", rest), ("held", held)]:
        if case in floors:
            floor = float(floors[case])
            print(f"mujoco-floor case={case} floor_us={floor:.2f} mujoco_us={med:.2f} "
                  f"ratio={floor / med:.2f}")


if __name__ == "__main__":
    main()
