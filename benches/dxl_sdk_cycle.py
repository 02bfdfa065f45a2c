#!/usr/bin/env python3
"""The anchor for the daemon's cycle on ptys: ROBOTIS `dynamixel-sdk` (Python) doing the same
wire work per cycle as the daemon (one 8-goal SYNC_WRITE of Goal Position, then eight READ_DATA
of Present Position) against the simulator's bus pty, as fast as it can.

    python3 benches/dxl_sdk_cycle.py BUS_PTY RETURN_DELAY_US [CYCLES]

Sets every servo's Return Delay Time (EEPROM address 5, 2 us units) first, then prints
`cycles_per_s <value>` and the count of failed reads. Start the simulator with bus timing:
`landing-gear sim --bus-timing --bus-link BUS_PTY --telemetry-link ...` (benches/run.sh does).
"""
import sys
import time

from dynamixel_sdk import COMM_SUCCESS, GroupSyncWrite, PacketHandler, PortHandler

IDS = range(1, 9)
GOAL_POSITION = 30
PRESENT_POSITION = 36
RETURN_DELAY_TIME = 5


def main():
    path = sys.argv[1]
    rdt_us = int(sys.argv[2])
    cycles = int(sys.argv[3]) if len(sys.argv) > 3 else 2000
    if not (0 <= rdt_us <= 508 and 10 <= cycles <= 10**6):
        sys.exit("RETURN_DELAY_US must be 0..508 and CYCLES 10..1e6")
    port = PortHandler(path)
    if not (port.openPort() and port.setBaudRate(1_000_000)):
        sys.exit(f"cannot open {path}")
    ph = PacketHandler(1.0)
    for dxl_id in IDS:
        for _ in range(5):
            if ph.write1ByteTxRx(port, dxl_id, RETURN_DELAY_TIME, rdt_us // 2)[0] == COMM_SUCCESS:
                break
        else:
            sys.exit(f"servo {dxl_id}: cannot set the Return Delay Time")
    # Goals at the servos' present positions: the legs do not move while the loop runs.
    goals = {}
    for dxl_id in IDS:
        value, result, _ = ph.read2ByteTxRx(port, dxl_id, PRESENT_POSITION)
        if result != COMM_SUCCESS:
            sys.exit(f"servo {dxl_id}: no present position")
        goals[dxl_id] = value
    sync = GroupSyncWrite(port, ph, GOAL_POSITION, 2)
    for dxl_id, g in goals.items():
        sync.addParam(dxl_id, [g & 0xFF, g >> 8])
    failed = 0
    t0 = time.perf_counter()
    for _ in range(cycles):
        sync.txPacket()
        for dxl_id in IDS:
            if ph.read2ByteTxRx(port, dxl_id, PRESENT_POSITION)[1] != COMM_SUCCESS:
                failed += 1
    wall = time.perf_counter() - t0
    print(f"cycles_per_s {cycles / wall:.1f}")
    print(f"failed_reads {failed}")
    port.closePort()


if __name__ == "__main__":
    main()
