#!/usr/bin/env python3
"""A client of the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1), written from the
protocol's description with the `websockets` package, independent of the Rust SDK.

Connects to URL, subscribes to every advertised channel, and until the server closes (or
--timeout-s): counts messages per topic, validates every JSON message against the JSON Schema its
channel advertised (`jsonschema`), and decodes every protobuf message (/tf, /scene) with the
FileDescriptorSet its channel advertised (`protobuf`), checking the scene's structure and that
each force arrow starts where the /tf chain of the same timestamp puts its foot. Prints one JSON
object. With --slow-ms it plays a client that falls behind: it reads one frame per that many ms
(and lets the library buffer only a few), so the server must drop for it.
"""
import argparse
import asyncio
import base64
import json
import math
import socket
import struct
import sys

import jsonschema
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

p = argparse.ArgumentParser()
p.add_argument("url")
p.add_argument("--timeout-s", type=float, default=120.0)
p.add_argument("--layout", help="a Foxglove layout whose plot paths must resolve in the stream")
p.add_argument("--slow-ms", type=float, default=0.0, help="read one frame per this many ms")
args = p.parse_args()

out = {"counts": {}, "errors": [], "advertised": [], "tf_frames": [], "scene_ids": [],
       "estimate_first_board_us": None, "estimate_last_board_us": None,
       "arrow_foot_max_m": None, "arrow_foot_checked": 0, "terrain_cubes": None}
# The last /tf by timestamp (ns): the scene of the same cycle is checked against it.
last_tf = {"stamp": None, "tf": {}}


def err(msg):
    if len(out["errors"]) < 20:
        out["errors"].append(msg)


def protobuf_class(schema_name, schema_b64):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))


def unit(q):
    return abs(math.sqrt(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2) - 1.0) < 1e-6


def stamp_ns(ts):
    return ts.seconds * 1_000_000_000 + ts.nanos


def qrot(q, v):
    """Rotates v by the unit quaternion q."""
    x, y, z, w = q.x, q.y, q.z, q.w
    tx, ty, tz = 2 * (y * v[2] - z * v[1]), 2 * (z * v[0] - x * v[2]), 2 * (x * v[1] - y * v[0])
    return (v[0] + w * tx + (y * tz - z * ty),
            v[1] + w * ty + (z * tx - x * tz),
            v[2] + w * tz + (x * ty - y * tx))


def world_position(frame):
    """The origin of `frame` in `world`, composing the /tf chain."""
    p = (0.0, 0.0, 0.0)
    while frame != "world":
        t = last_tf["tf"][frame]
        r = qrot(t.rotation, p)
        p = (r[0] + t.translation.x, r[1] + t.translation.y, r[2] + t.translation.z)
        frame = t.parent_frame_id
    return p


def check_tf(msg):
    frames = sorted(t.child_frame_id for t in msg.transforms)
    if not out["tf_frames"]:
        out["tf_frames"] = frames
    if len(msg.transforms) != 13:
        err(f"/tf: {len(msg.transforms)} transforms")
    links = {}
    for t in msg.transforms:
        if not unit(t.rotation):
            err(f"/tf: {t.child_frame_id} rotation not unit")
        if t.child_frame_id.startswith(("shin_", "foot_")):
            v = t.translation
            links.setdefault(t.child_frame_id[:4], set()).add(round(math.sqrt(v.x**2 + v.y**2 + v.z**2), 9))
    # Every leg has the same link lengths (one per kind).
    for k, lengths in links.items():
        if len(lengths) != 1:
            err(f"/tf: {k} link lengths differ {lengths}")
    if msg.transforms:
        last_tf["stamp"] = stamp_ns(msg.transforms[0].timestamp)
        last_tf["tf"] = {t.child_frame_id: t for t in msg.transforms}


LEGS = ["LF", "RF", "LB", "RB"]


def check_scene(msg):
    ids = sorted(e.id for e in msg.entities)
    if not out["scene_ids"]:
        out["scene_ids"] = ids
    if ids != out["scene_ids"]:
        err(f"/scene: entities {ids} after {out['scene_ids']}")
    for e in msg.entities:
        if e.id == "legs" and (len(e.lines) != 4 or any(len(l.points) != 3 for l in e.lines)):
            err("/scene: legs must be 4 lines of 3 points")
        if e.id == "terrain":
            if not e.cubes or e.frame_id != "world":
                err("/scene: terrain must be cubes in world")
            out["terrain_cubes"] = len(e.cubes)
        if e.id == "forces":
            if len(e.arrows) != 4 or any(a.shaft_length < 0 for a in e.arrows):
                err("/scene: forces must be 4 arrows, lengths >= 0")
                continue
            if e.frame_id != "world":
                err(f"/scene: forces in {e.frame_id}")
            # Same cycle as the last /tf: every arrow starts at its foot.
            if last_tf["stamp"] == stamp_ns(e.timestamp):
                for leg, a in zip(LEGS, e.arrows):
                    f = world_position(f"foot_{leg}")
                    p = a.pose.position
                    d = math.dist(f, (p.x, p.y, p.z))
                    out["arrow_foot_max_m"] = max(out["arrow_foot_max_m"] or 0.0, d)
                out["arrow_foot_checked"] += 1


first_json = {}


def check_layout(path):
    """Every Plot and StateTransitions path /topic.field[i] (optional .@modifier) names a
    streamed topic and field."""
    layout = json.load(open(path))
    n = 0
    for pid, cfg in layout["configById"].items():
        if not pid.startswith(("Plot!", "StateTransitions!")):
            continue
        for entry in cfg["paths"]:
            n += 1
            ref = entry["value"].split(".@")[0]
            topic, _, field = ref.partition(".")
            if topic not in first_json:
                err(f"layout {pid}: {topic} not streamed")
                continue
            name, _, index = field.partition("[")
            value = first_json[topic].get(name, KeyError)
            if value is KeyError:
                err(f"layout {pid}: {topic} has no field {name}")
            elif index and not (isinstance(value, list) and int(index.rstrip("]")) < len(value)):
                err(f"layout {pid}: {ref} out of range")
    out["layout_paths_checked"] = n
    panels = [k.split("!")[0] for k in layout["configById"]]
    out["layout_panels"] = sorted(panels)


async def main():
    channels = {}
    subs = {}
    next_sub = 1
    # A slow client lets the library and the kernel buffer only a little (a 4 KiB receive
    # window), so the backlog is the server's.
    queue = 2 if args.slow_ms > 0 else 1024
    sock = None
    if args.slow_ms > 0:
        host, _, port = args.url.removeprefix("ws://").rpartition(":")
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect((host, int(port)))
    async with websockets.connect(args.url, subprotocols=["foxglove.sdk.v1"], max_size=None,
                                  max_queue=queue, sock=sock) as ws:
        if ws.subprotocol != "foxglove.sdk.v1":
            err(f"subprotocol {ws.subprotocol}")
        try:
            while True:
                frame = await ws.recv()
                if args.slow_ms > 0:
                    await asyncio.sleep(args.slow_ms / 1000.0)
                if isinstance(frame, str):
                    m = json.loads(frame)
                    if m.get("op") == "advertise":
                        new = []
                        for c in m["channels"]:
                            channels[c["id"]] = c
                            out["advertised"].append(c["topic"])
                            if c["encoding"] == "json":
                                c["validator"] = jsonschema.Draft202012Validator(json.loads(c["schema"]))
                            elif c["encoding"] == "protobuf":
                                c["cls"] = protobuf_class(c["schemaName"], c["schema"])
                            subs[next_sub] = c
                            new.append({"id": next_sub, "channelId": c["id"]})
                            next_sub += 1
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                    continue
                if frame[0] != 1:
                    continue
                sub_id, _log_time = struct.unpack_from("<IQ", frame, 1)
                payload = frame[13:]
                c = subs.get(sub_id)
                if c is None:
                    err(f"message for unknown subscription {sub_id}")
                    continue
                topic = c["topic"]
                out["counts"][topic] = out["counts"].get(topic, 0) + 1
                if c["encoding"] == "json":
                    value = json.loads(payload)
                    first_json.setdefault(topic, value)
                    for e in c["validator"].iter_errors(value):
                        err(f"{topic}: {e.message}")
                    if topic in ("/estimate", "/sim/truth"):
                        b = value.get("board_time_us")
                        if out["estimate_first_board_us"] is None:
                            out["estimate_first_board_us"] = b
                        out["estimate_last_board_us"] = b
                else:
                    msg = c["cls"].FromString(payload)
                    if topic == "/tf":
                        check_tf(msg)
                    elif topic == "/scene":
                        check_scene(msg)
        except websockets.ConnectionClosed:
            pass


try:
    asyncio.run(asyncio.wait_for(main(), args.timeout_s))
except asyncio.TimeoutError:
    out["timed_out"] = True
if args.layout:
    check_layout(args.layout)
json.dump(out, sys.stdout)
print()
