#!/usr/bin/env python3
"""A flight controller's side of `--mavlink`, with pymavlink (independent of the Rust crate).

Listens on udpin:127.0.0.1:PORT (PORT 0: any free port), prints "ready PORT" once bound, then records what the gear says:
every change of EXTENDED_SYS_STATE.landed_state with the time_boot_ms of the SYSTEM_TIME sent
just before it, the HEARTBEATs' type/autopilot/component, and STATUSTEXTs. After the first
ON_GROUND it sends COMMAND_LONG MAV_CMD_AIRFRAME_CONFIGURATION (gear 0 up) and records the
COMMAND_ACK. Ends after --quiet-s seconds without a message (the run is over) or --timeout-s,
and prints one JSON object.
"""
import argparse
import json
import sys
import time

from pymavlink import mavutil

p = argparse.ArgumentParser()
p.add_argument("port", type=int)
p.add_argument("--quiet-s", type=float, default=3.0)
p.add_argument("--timeout-s", type=float, default=120.0)
p.add_argument("--no-reset", action="store_true")
args = p.parse_args()

m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{args.port}", source_system=255, source_component=190)
print("ready", m.port.getsockname()[1], flush=True)

out = {
    "transitions": [],  # [landed_state, time_boot_ms]
    "heartbeats": 0,
    "heartbeat": None,
    "statustext": [],
    "ack": None,
    "reset_sent_after_ms": None,
    "bad_crc": 0,
}
last_boot_ms = None
landed = None
start = time.monotonic()
last_msg = None
reset_sent = False
while True:
    now = time.monotonic()
    if now - start > args.timeout_s:
        out["timed_out"] = True
        break
    if last_msg is not None and now - last_msg > args.quiet_s:
        break
    msg = m.recv_match(blocking=True, timeout=0.2)
    if msg is None:
        continue
    last_msg = time.monotonic()
    t = msg.get_type()
    if t == "BAD_DATA":
        out["bad_crc"] += 1
        continue
    src = (msg.get_srcSystem(), msg.get_srcComponent())
    if t == "HEARTBEAT":
        out["heartbeats"] += 1
        out["heartbeat"] = {
            "type": msg.type,
            "autopilot": msg.autopilot,
            "system": src[0],
            "component": src[1],
            "mavlink_version": msg.mavlink_version,
        }
    elif t == "SYSTEM_TIME":
        last_boot_ms = msg.time_boot_ms
    elif t == "EXTENDED_SYS_STATE":
        if msg.landed_state != landed:
            landed = msg.landed_state
            out["transitions"].append([landed, last_boot_ms])
        if (
            not args.no_reset
            and not reset_sent
            and landed == mavutil.mavlink.MAV_LANDED_STATE_ON_GROUND
        ):
            m.mav.command_long_send(
                src[0], src[1],
                mavutil.mavlink.MAV_CMD_AIRFRAME_CONFIGURATION,
                0, 0, 1, 0, 0, 0, 0, 0,
            )
            reset_sent = True
            out["reset_sent_after_ms"] = last_boot_ms
    elif t == "STATUSTEXT":
        out["statustext"].append([msg.severity, msg.text])
    elif t == "COMMAND_ACK":
        out["ack"] = {"command": msg.command, "result": msg.result}

json.dump(out, sys.stdout)
print()
