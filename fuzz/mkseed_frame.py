#!/usr/bin/env python3
"""mkseed_frame.py — seeds for fuzz_frame that reach the emulator's long-run states.

The mutated seeds of the first campaigns were at most 170 bytes (a handful of
requests): libFuzzer grows inputs slowly, so states that take hundreds of exchanges
(a whole servo slew at the velocity limit, a force or stroke interlock trip, the slow
SAFE ramp reaching AT_SAFE, a run change mid-session, seq wrapping) were rarely or
never reached. These byte streams are what a client sends (Modbus TCP, big-endian,
registers of src/kb_regmap.h). libmodbus answers its own exceptions (bad address,
unknown function) and then flushes the rest of the stream, as the real server does,
so each seed that provokes one ends with it.

Usage: mkseed_frame.py DIR   (writes DIR/seed-*.bin; a development tool, not run by make;
       merged into fuzz/corpus/frame with -merge=1, where they are named by content hash)
"""
import math
import os
import struct
import sys

tid = 0


def adu(pdu, unit=1):
    global tid
    tid = (tid + 1) & 0xFFFF
    return struct.pack(">HHHB", tid, 0, len(pdu) + 1, unit) + pdu


def f32(v):
    return struct.pack(">f", v)


def cmd_block(control, run, seq, pos):
    return struct.pack(">HHHH", control, run, seq & 0xFFFF, 0) + f32(pos)


def exchange(control, run, seq, pos):
    """FC 0x17: write the command block (0..5), read the measurement block (16..37)."""
    return adu(struct.pack(">BHHHHB", 0x17, 16, 22, 0, 6, 12) + cmd_block(control, run, seq, pos))


def write_multiple(addr, regs):
    return adu(struct.pack(">BHHB", 0x10, addr, len(regs), 2 * len(regs)) + b"".join(regs))


def write_single(addr, value):
    return adu(struct.pack(">BHH", 0x06, addr, value))


def read(fc, addr, n):
    return adu(struct.pack(">BHH", fc, addr, n))


def u16(v):
    return struct.pack(">H", v & 0xFFFF)


ENABLE, SAFE, CLEAR = 1, 2, 4
seeds = {}

# A recorded run: setup reads, dials, 150 samples of a gait-like sine, a run change,
# then SAFE to the end of the test.
s = read(3, 64, 18) + write_multiple(66, [u16(90), u16(90)])
seq = 0
for k in range(150):
    s += exchange(ENABLE, 1, seq, 0.02 + 0.015 * math.sin(2 * math.pi * k / 75))
    seq += 1
s += read(4, 16, 22)
for k in range(60):
    s += exchange(ENABLE, 2, seq, 0.02 + 0.015 * math.sin(2 * math.pi * k / 30))
    seq += 1
for k in range(40):
    s += exchange(SAFE, 2, seq, 0.0)
    seq += 1
seeds["session"] = s

# Full-stroke steps: the servo slews at its velocity limit (SATURATED), commands past
# the stroke are clamped (CLAMPED), fast reversals load the cylinder towards the force
# interlock; then CLEAR and SAFE.
s = b""
seq = 0
for rep in range(4):
    for target, n in ((0.06, 40), (-0.02, 40)):
        for k in range(n):
            s += exchange(ENABLE, 3, seq, target)
            seq += 1
for k in range(5):
    s += exchange(ENABLE | CLEAR, 3, seq, 0.02)
    seq += 1
for k in range(30):
    s += exchange(SAFE, 3, seq, 0.02)
    seq += 1
seeds["slew-trip"] = s

# Small steps onto the stroke ends: a step too short to saturate the servo overshoots
# (damping 0.7) into the end stop, which the emulator holds and flags.
s = b""
seq = 0
for target, n in ((0.040, 80), (0.045, 30), (0.0, 80), (-0.005, 30), (0.044, 60), (0.0455, 30)):
    for k in range(n):
        s += exchange(ENABLE, 7, seq, target)
        seq += 1
seeds["stroke-end"] = s

# Close to safe_position, SAFE ramps there at 0.02 m/s and reports AT_SAFE; seq wraps
# through 65535; ENABLE is dropped (hold) and taken again.
s = b""
seq = 65500
for k in range(20):
    s += exchange(ENABLE, 4, seq, 0.0055)
    seq += 1
for k in range(40):
    s += exchange(SAFE, 4, seq, 0.03)
    seq += 1
for k in range(10):
    s += exchange(0, 4, seq, 0.03)
    seq += 1
for k in range(10):
    s += exchange(ENABLE, 0, seq, 0.01)
    seq += 1
seeds["safe-hold-wrap"] = s

# Setup writes the emulator accepts and refuses (its own exceptions 2 and 3 keep the
# stream going): dials valid and not, safe_position in, out of the stroke and NaN,
# read-only registers, the reserved word, single-register writes, mask write (ex. 1).
s = b""
for df, de in ((0, 0), (180, 90), (90, 180), (45, 90), (90, 1000)):
    s += write_multiple(66, [u16(df), u16(de)])
    s += exchange(ENABLE, 5, df + de, 0.01)
for v in (0.005, 0.04, 0.2, float("nan"), float("inf"), -0.01):
    s += write_multiple(68, [f32(v)])
    s += exchange(SAFE, 5, 7, 0.01)
s += write_multiple(16, [u16(0)])          # measurement block: read-only
s += write_multiple(70, [f32(0.1)])        # stroke_min: read-only
s += write_multiple(64, [u16(2), u16(0x4B42)])
s += write_multiple(3, [u16(0xFFFF)])      # reserved
s += write_multiple(4, [f32(float("nan"))])
s += write_single(0, ENABLE) + write_single(1, 9) + write_single(2, 3) + write_single(66, 180)
s += write_single(67, 7) + write_single(65, 1) + write_single(81, 0)
s += write_multiple(0, [u16(ENABLE), u16(6), u16(1), u16(0)] + [f32(0.02)])
s += adu(struct.pack(">BHHH", 0x16, 0, 0xFFFF, 0x0001))  # mask write: refused by the frame
s += read(3, 0, 82) + read(4, 0, 82) + read(3, 81, 1)
seeds["setup"] = s

# Requests libmodbus answers itself (exception, then the stream is flushed): each seed
# is a valid exchange followed by one of them.
head = exchange(ENABLE, 6, 1, 0.01)
for name, pdu in (
    ("read-past-end", struct.pack(">BHH", 3, 80, 3)),
    ("read-input-past-end", struct.pack(">BHH", 4, 82, 1)),
    ("read-too-many", struct.pack(">BHH", 3, 0, 126)),
    ("coils", struct.pack(">BHH", 1, 0, 8)),
    ("discrete", struct.pack(">BHH", 2, 0, 8)),
    ("write-coil", struct.pack(">BHH", 5, 0, 0xFF00)),
    ("write-coils", struct.pack(">BHHBB", 0x0F, 0, 8, 1, 0xFF)),
    ("report-slave-id", struct.pack(">B", 0x11)),
    ("exception-status", struct.pack(">B", 0x07)),
    ("unknown-fc", struct.pack(">B", 0x2B) + b"\x0e\x01\x00"),
    ("fc17-read-past-end", struct.pack(">BHHHHB", 0x17, 80, 4, 0, 6, 12) + cmd_block(ENABLE, 6, 2, 0.01)),
    ("fc17-write-readonly", struct.pack(">BHHHHB", 0x17, 16, 22, 16, 6, 12) + cmd_block(ENABLE, 6, 2, 0.01)),
    ("fc17-bad-count", struct.pack(">BHHHHB", 0x17, 16, 22, 0, 6, 10) + cmd_block(ENABLE, 6, 2, 0.01)),
    ("fc10-too-many", struct.pack(">BHHB", 0x10, 0, 124, 248) + b"\x00" * 248),
):
    seeds["lm-" + name] = head + adu(pdu)
# Other unit ids and a wrong protocol id.
seeds["units"] = adu(struct.pack(">BHH", 3, 16, 22), unit=0) + adu(struct.pack(">BHH", 3, 16, 22), unit=0xFF) + \
    struct.pack(">HHHB", 99, 1, 6, 1) + struct.pack(">BHH", 3, 16, 22)

out = sys.argv[1] if len(sys.argv) > 1 else "."
os.makedirs(out, exist_ok=True)
for name, data in seeds.items():
    with open(os.path.join(out, "seed-%s.bin" % name), "wb") as fp:
        fp.write(data)
