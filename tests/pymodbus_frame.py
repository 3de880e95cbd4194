#!/usr/bin/python3
"""A load frame written with Debian's python3-pymodbus, independent of kneebench's C code:
the third-party peer the daemon must record from (kneebench-registers(7) map, lockstep
clock). It knows nothing of the thesis models: a first-order servo (30 Hz) and a plain
spring-damper cylinder, enough to check that what the daemon records is what this frame
served.

usage: pymodbus_frame.py [--port N] [--safe M]
Prints "port N" on stdout once it listens (port 0 picks a free port).
Every command-block write (FC 0x17 or 0x10) is one lockstep tick of 1/361.4 s.
"""
import argparse
import asyncio
import math
import struct
import sys

from pymodbus.datastore import ModbusSequentialDataBlock, ModbusServerContext, ModbusSlaveContext
from pymodbus.server.async_io import ModbusTcpServer

RATE = 361.4
DT = 1.0 / RATE
CMD, MEAS, INFO = 0, 16, 64
ENABLE, SAFE = 1, 2
ST_ENABLED, ST_SAFE, ST_AT_SAFE, ST_RUN, ST_LOCKSTEP = 1, 2, 4, 16, 32
DAMPING, STIFFNESS = 3000.0, 20000.0   # N s/m, N/m


def words(fmt, v):
    b = struct.pack(fmt, v)
    return [int.from_bytes(b[i:i + 2], "big") for i in range(0, len(b), 2)]


def value(fmt, regs):
    return struct.unpack(fmt, b"".join(r.to_bytes(2, "big") for r in regs))[0]


class Frame(ModbusSequentialDataBlock):
    def __init__(self, safe):
        super().__init__(0, [0] * 82)
        self.x = self.v = 0.0
        self.clock = self.run_time = 0.0
        self.sample = self.run_sample = 0
        self.run = 0
        self.safe = safe
        info = [1, 0x4B42, 0, 0] + words(">f", safe) + words(">f", -0.001) + \
            words(">f", 0.030) + words(">f", 1.0) + words(">f", 20000.0) + \
            words(">f", RATE) + [1, 0]
        super().setValues(INFO, info)

    def setValues(self, address, values):
        super().setValues(address, values)
        if address != CMD or len(values) < 6:
            return
        control, run, seq = values[0], values[1], values[2]
        cmd = value(">f", values[4:6])
        if run != self.run:
            self.run, self.run_time, self.run_sample = run, 0.0, 0
        status = ST_LOCKSTEP | (ST_RUN if run else 0)
        if control & SAFE:
            cmd = self.safe
            status |= ST_SAFE
            if abs(self.x - self.safe) < 1e-5 and abs(self.v) < 1e-3:
                status |= ST_AT_SAFE
        elif control & ENABLE:
            status |= ST_ENABLED
        force = DAMPING * self.v + STIFFNESS * self.x
        meas = [status, 0, seq, self.run] + words(">I", self.sample) + \
            words(">d", self.clock) + words(">d", self.run_time) + \
            words(">f", self.x) + words(">f", force) + words(">f", cmd) + \
            words(">I", self.run_sample)
        super().setValues(MEAS, meas)
        # the command acts from now on: one lockstep tick of a 30 Hz first-order servo
        if control & (ENABLE | SAFE):
            a = 1.0 - math.exp(-2 * math.pi * 30.0 * DT)
            nx = self.x + (cmd - self.x) * a
            self.v = (nx - self.x) / DT
            self.x = nx
        else:
            self.v = 0.0
        self.clock += DT
        self.run_time += DT
        self.sample += 1
        self.run_sample += 1


async def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--safe", type=float, default=0.0)
    a = ap.parse_args()
    block = Frame(a.safe)
    ctx = ModbusServerContext(slaves=ModbusSlaveContext(hr=block, ir=block, zero_mode=True),
                              single=True)
    server = ModbusTcpServer(ctx, address=("127.0.0.1", a.port), allow_reuse_address=True)
    task = asyncio.create_task(server.serve_forever())
    await server.serving
    print("port", server.server.sockets[0].getsockname()[1], flush=True)
    await task


if __name__ == "__main__":
    try:
        asyncio.run(main())
    except KeyboardInterrupt:
        sys.exit(0)
