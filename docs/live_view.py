#!/usr/bin/env python3
"""Renders what a Foxglove-protocol client receives from `--live` as the shipped layout shows it
(config/foxglove-layout.json): the 3D view beside distance/stage, attitude, foot pressure and
hip-foot distance (present and goal). It is not a screenshot of the Foxglove app: it is this
client's own drawing of the data it received.

    python3 docs/live_view.py ws://127.0.0.1:8765 docs/live-view.png &
    landing-gear land --realtime --live 127.0.0.1:8765

Needs `pip install websockets protobuf matplotlib`. Waits up to 30 s for the server, subscribes
to every channel until the server closes (the landing ends), then draws the last /scene with the
/tf of the same cycle.
"""
import asyncio
import base64
import json
import struct
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import websockets  # noqa: E402
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

LEGS = ["LF", "RF", "LB", "RB"]
STAGES = ["flight", "approach", "landing1", "landing2", "locked"]


def protobuf_class(name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


async def receive(url):
    data = {"/estimate": [], "/present": [], "/panel": [], "/sim/truth": []}
    last = {"tf": None, "scene": None, "pair": None}
    subs = {}
    # Started before the landing: wait for the server (30 s) so the whole landing is received.
    for _ in range(300):
        try:
            ws = await websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None)
            break
        except OSError:
            await asyncio.sleep(0.1)
    else:
        sys.exit(f"no server at {url}")
    async with ws:
        try:
            while True:
                frame = await ws.recv()
                if isinstance(frame, str):
                    m = json.loads(frame)
                    if m.get("op") == "advertise":
                        new = []
                        for c in m["channels"]:
                            sid = len(subs) + 1
                            if c["encoding"] == "protobuf":
                                c["cls"] = protobuf_class(c["schemaName"], c["schema"])
                            subs[sid] = c
                            new.append({"id": sid, "channelId": c["id"]})
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    continue
                if frame[0] != 1:
                    continue
                sid, _ = struct.unpack_from("<IQ", frame, 1)
                c = subs[sid]
                if c["encoding"] == "json":
                    if c["topic"] in data:
                        data[c["topic"]].append(json.loads(frame[13:]))
                    continue
                msg = c["cls"].FromString(frame[13:])
                if c["topic"] == "/tf":
                    last["tf"] = msg
                elif c["topic"] == "/scene":
                    last["scene"] = msg
                    tf = last["tf"]
                    # Same cycle (the two channels' classes differ: compare the values).
                    if tf and tf.transforms and ns(tf.transforms[0].timestamp) == ns(msg.entities[0].timestamp):
                        last["pair"] = (tf, msg)
        except websockets.ConnectionClosed:
            pass
    return data, last["pair"]


def ns(ts):
    return ts.seconds * 1_000_000_000 + ts.nanos


def qrot(q, v):
    x, y, z, w = q.x, q.y, q.z, q.w
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + (y * tz - z * ty), v[1] + w * ty + (z * tx - x * tz),
            v[2] + w * tz + (x * ty - y * tx))


def to_world(tfs, frame, p):
    while frame != "world":
        t = tfs[frame]
        r = qrot(t.rotation, p)
        p = (r[0] + t.translation.x, r[1] + t.translation.y, r[2] + t.translation.z)
        frame = t.parent_frame_id
    return p


def cube_faces(c, frame, tfs):
    sx, sy, sz = c.size.x / 2, c.size.y / 2, c.size.z / 2
    corners = [(a * sx, b * sy, d * sz) for a in (-1, 1) for b in (-1, 1) for d in (-1, 1)]
    pts = []
    for v in corners:
        r = qrot(c.pose.orientation, v)
        p = (r[0] + c.pose.position.x, r[1] + c.pose.position.y, r[2] + c.pose.position.z)
        pts.append(to_world(tfs, frame, p))
    idx = [(0, 1, 3, 2), (4, 5, 7, 6), (0, 1, 5, 4), (2, 3, 7, 6), (0, 2, 6, 4), (1, 3, 7, 5)]
    return [[pts[i] for i in f] for f in idx]


def clip_top(face, window):
    """The part of a planar face over the x/y window (by its x/y bounds), on the face's plane."""
    (x0, y0, z0), p1, p2 = face[0], face[1], face[3]
    u = [p1[i] - face[0][i] for i in range(3)]
    v = [p2[i] - face[0][i] for i in range(3)]
    n = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    xs, ys = [p[0] for p in face], [p[1] for p in face]
    lo_x, hi_x = max(min(xs), window[0]), min(max(xs), window[1])
    lo_y, hi_y = max(min(ys), window[2]), min(max(ys), window[3])
    if lo_x >= hi_x or lo_y >= hi_y or abs(n[2]) < 1e-9:
        return None

    def z(x, y):
        return z0 - (n[0] * (x - x0) + n[1] * (y - y0)) / n[2]

    return [(x, y, z(x, y)) for x, y in ((lo_x, lo_y), (hi_x, lo_y), (hi_x, hi_y), (lo_x, hi_y))]


def draw_scene(ax, pair):
    tf, scene = pair
    tfs = {t.child_frame_id: t for t in tf.transforms}
    body = tfs["body"].translation
    r = 0.3
    window = (body.x - r, body.x + r, body.y - r, body.y + r)
    # Terrain first, the gear over it (matplotlib does not sort large faces by depth well).
    ax.computed_zorder = False
    order = sorted(scene.entities, key=lambda e: e.id != "terrain")
    for z, e in enumerate(order):
        for c in e.cubes:
            rgba = (c.color.r, c.color.g, c.color.b, c.color.a)
            faces = cube_faces(c, e.frame_id, tfs)
            if e.id == "terrain":
                # The top face (the ground surface), cut to the window around the body.
                faces = [clip_top(faces[-1], window)]
                if faces[0] is None:
                    continue
                rgba = (c.color.r, c.color.g, c.color.b, 0.35)
            ax.add_collection3d(Poly3DCollection(faces, facecolor=rgba, zorder=z,
                                                 edgecolor=(0.2, 0.2, 0.2, 0.5), linewidth=0.5))
        for line in e.lines:
            pts = [to_world(tfs, e.frame_id, (p.x, p.y, p.z)) for p in line.points]
            ax.plot(*zip(*pts), color=(line.color.r, line.color.g, line.color.b), linewidth=3,
                    marker="o", markersize=3, zorder=10)
        for a in e.arrows:
            p = to_world(tfs, e.frame_id, (a.pose.position.x, a.pose.position.y, a.pose.position.z))
            d = qrot(a.pose.orientation, (1.0, 0.0, 0.0))
            n = a.shaft_length + a.head_length
            ax.quiver(*p, *(n * x for x in d), color="red", linewidth=2, arrow_length_ratio=0.25,
                      zorder=11)
    ax.set_xlim(body.x - r, body.x + r)
    ax.set_ylim(body.y - r, body.y + r)
    ax.set_zlim(body.z - 0.4, body.z + 0.2)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.view_init(elev=20, azim=-60)
    ax.set_title("3D: /tf + /scene (last cycle received)")


def t_of(msgs, t0):
    return [(m["host_time_ns"] - t0) * 1e-9 for m in msgs]


def main():
    url, out = sys.argv[1], sys.argv[2]
    data, pair = asyncio.run(receive(url))
    est, pres, panel = data["/estimate"], data["/present"], data["/panel"]
    if not est or pair is None:
        sys.exit(f"nothing to draw: {len(est)} estimates, scene {pair is not None}")
    t0 = est[0]["host_time_ns"]
    fig = plt.figure(figsize=(16, 9))
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    draw_scene(ax3, pair)
    axes = [fig.add_subplot(4, 2, 2 * i + 2) for i in range(4)]
    te = t_of(est, t0)
    a = axes[0]
    a.plot(te, [m["range_filtered_mm"] for m in est], label="ToF distance (mm)")
    a.set_ylabel("distance (mm)")
    s = a.twinx()
    s.step(t_of(panel, t0), [m["stage"] for m in panel], where="post", color="black",
           linewidth=1, label="stage")
    s.set_yticks(range(5), STAGES, fontsize=7)
    a.set_title("Distance sensor and stage (/estimate, /panel)")
    a = axes[1]
    a.plot(te, [m["roll_rad"] * 57.29578 for m in est], label="roll")
    a.plot(te, [m["pitch_rad"] * 57.29578 for m in est], label="pitch")
    a.set_ylabel("deg")
    a.set_title("Attitude (/estimate)")
    a = axes[2]
    for i, leg in enumerate(LEGS):
        a.plot(te, [m["fsr_filtered"][i] for m in est], label=leg)
    a.set_ylabel("counts")
    a.set_title("Foot pressure, FSR filtered (/estimate)")
    a = axes[3]
    tp, tg = t_of(pres, t0), t_of(panel, t0)
    for i, leg in enumerate(LEGS):
        line, = a.plot(tp, [m["hip_foot_m"][i] for m in pres], label=leg)
        a.plot(tg, [m["goal_hip_foot_m"][i] for m in panel], "--", color=line.get_color(),
               linewidth=0.8)
    a.set_ylabel("m")
    a.set_xlabel("host time since the first /estimate received (s)")
    a.set_title("Hip-foot z-distance: present (solid), goal (dashed) (/present, /panel)")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, loc="upper right")
    fig.suptitle(f"landing-gear --live as received by a Foxglove WebSocket client ({url}): "
                 f"{len(est)} /estimate messages", fontsize=11)
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    print(f"{out}: {len(est)} /estimate, {len(pres)} /present, {len(panel)} /panel")


main()
