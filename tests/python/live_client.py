#!/usr/bin/env python3
"""A client of the Foxglove WebSocket protocol (subprotocol foxglove.sdk.v1), written from the
protocol's description with the `websockets` package, independent of the Rust SDK.

Connects to URL, subscribes to every advertised channel, and until the server closes (or
--timeout-s): counts messages per topic, validates every JSON message against the JSON Schema its
channel advertised (`jsonschema`), and decodes every protobuf message (/tf, /scene) with the
FileDescriptorSet its channel advertised (`protobuf`), checking the scene's structure. Prints one
JSON object.
"""
import argparse
import asyncio
import base64
import json
import math
import struct
import sys

import jsonschema
import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

p = argparse.ArgumentParser()
p.add_argument("url")
p.add_argument("--timeout-s", type=float, default=120.0)
p.add_argument("--layout", help="a Foxglove layout whose plot paths must resolve in the stream")
args = p.parse_args()

out = {"counts": {}, "errors": [], "advertised": [], "tf_frames": [], "scene_ids": [],
       "estimate_first_board_us": None, "estimate_last_board_us": None}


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


def check_scene(msg):
    ids = sorted(e.id for e in msg.entities)
    if not out["scene_ids"]:
        out["scene_ids"] = ids
    if ids != ["body", "fsr", "ground", "legs"]:
        err(f"/scene: entities {ids}")
    for e in msg.entities:
        if e.id == "legs" and (len(e.lines) != 4 or any(len(l.points) != 3 for l in e.lines)):
            err("/scene: legs must be 4 lines of 3 points")
        if e.id == "fsr":
            if len(e.arrows) != 4 or any(a.shaft_length < 0 for a in e.arrows):
                err("/scene: fsr must be 4 arrows, lengths >= 0")
            # The arrows start at the feet; the lowest foot is on the ground (z = 0).
            lowest = min(a.pose.position.z for a in e.arrows)
            if abs(lowest) > 1e-6:
                err(f"/scene: lowest foot at z = {lowest}")


first_json = {}


def check_layout(path):
    """Every Plot path /topic.field[i] (optional .@modifier) names a streamed topic and field."""
    layout = json.load(open(path))
    n = 0
    for pid, cfg in layout["configById"].items():
        if not pid.startswith("Plot!"):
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
    async with websockets.connect(args.url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        if ws.subprotocol != "foxglove.sdk.v1":
            err(f"subprotocol {ws.subprotocol}")
        try:
            while True:
                frame = await ws.recv()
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
                    if topic == "/estimate":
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
