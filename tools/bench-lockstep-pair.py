#!/usr/bin/python3
# A python-can lockstep pair over a SocketCAN interface: the reference rate for tools/bench-loop.
#
# Two processes, the same frames as stagectl's lockstep (stagectl/protocol/messages.hpp,
# codec.cpp): the "drive" sends encoder frame k (id 0x180 + node, 8 bytes, CAN FD with BRS) and
# waits for the actuator frame echoing k (id 0x200 + node, 8 bytes, FD, BRS); the "controller"
# answers each encoder frame with an actuator frame carrying the same sequence. Each process
# binds its own socket with a kernel filter on the one identifier it receives, as ours do.
# Prints one JSON line: {"cycles": N, "wall_s": T, "rate": N / T}.
#
# Usage: bench-lockstep-pair.py [--interface vcan0] [--node 1] [--seconds 5] [--cycles 0]
# /usr/bin/python3 on purpose: python3-can is a Debian package, another python3 on PATH may
# not have it.
import argparse
import json
import os
import signal
import sys
import time

import can

ENCODER_BASE = 0x180
ACTUATOR_BASE = 0x200


def frame(can_id, sequence):
    data = sequence.to_bytes(2, "little") + bytes(6)
    return can.Message(arbitration_id=can_id, data=data, is_extended_id=False, is_fd=True,
                       bitrate_switch=True)


def bus(interface, can_id):
    return can.Bus(interface="socketcan", channel=interface, fd=True,
                   can_filters=[{"can_id": can_id, "can_mask": 0x7FF, "extended": False}])


def controller(interface, node, ready_w):
    b = bus(interface, ENCODER_BASE + node)
    os.write(ready_w, b"r")
    os.close(ready_w)
    try:
        while True:
            m = b.recv(timeout=2.0)
            if m is None:
                return  # the drive stopped
            sequence = int.from_bytes(m.data[0:2], "little")
            b.send(frame(ACTUATOR_BASE + node, sequence))
    finally:
        b.shutdown()


def drive(interface, node, seconds, max_cycles):
    b = bus(interface, ACTUATOR_BASE + node)
    # One unmeasured round trip: both processes are set up and scheduled.
    k = 0
    b.send(frame(ENCODER_BASE + node, k))
    if b.recv(timeout=5.0) is None:
        sys.exit("bench-lockstep-pair: no answer from the controller process")
    cycles = 0
    start = time.monotonic()
    end = start + seconds
    while True:
        k = (k + 1) & 0xFFFF
        b.send(frame(ENCODER_BASE + node, k))
        while True:
            m = b.recv(timeout=1.0)
            if m is None:
                sys.exit(f"bench-lockstep-pair: no echo of {k}")
            if int.from_bytes(m.data[0:2], "little") == k:
                break
        cycles += 1
        if max_cycles > 0 and cycles >= max_cycles:
            break
        # Checking the clock every 64 cycles keeps its system calls out of the measured rate.
        if max_cycles <= 0 and cycles % 64 == 0 and time.monotonic() >= end:
            break
    wall = time.monotonic() - start
    b.shutdown()
    return cycles, wall


def main():
    p = argparse.ArgumentParser(description="python-can lockstep pair")
    p.add_argument("--interface", default="vcan0")
    p.add_argument("--node", type=int, default=1)
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--cycles", type=int, default=0, help="stop after N cycles (0: --seconds)")
    a = p.parse_args()
    ready_r, ready_w = os.pipe()
    pid = os.fork()
    if pid == 0:
        os.close(ready_r)

        def stop(*_):
            raise SystemExit(0)

        # A normal exit (atexit handlers, buffered output) also when the drive ends it.
        signal.signal(signal.SIGTERM, stop)
        controller(a.interface, a.node, ready_w)
        sys.exit(0)
    os.close(ready_w)
    os.read(ready_r, 1)  # the controller's socket is bound: no frame goes unheard
    os.close(ready_r)
    cycles, wall = drive(a.interface, a.node, a.seconds, a.cycles)
    os.kill(pid, signal.SIGTERM)
    os.waitpid(pid, 0)
    print(json.dumps({"cycles": cycles, "wall_s": wall, "rate": cycles / wall}))


if __name__ == "__main__":
    main()
