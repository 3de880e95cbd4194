#!/usr/bin/env python3
"""hold_proxy — a transparent Modbus TCP proxy between kneebenchd and its frame that
holds one request of the daemon at a known point of the campaign until told "go" on
stdin, so that a test can act while the daemon waits for the answer (frame.timeout_s
long enough), whatever the machine's load. Nothing else changes: a lockstep frame sees
the same requests in the same order, so the campaign is the one recorded without it.

    hold_proxy.py UPSTREAM_PORT HOLD...

prints "port PORT" once listening, then "held N" (N: the request's number among all)
at each hold. A HOLD is
    rN   the Nth request of any kind;
    xN   the Nth sample exchange (FC 0x17 write-and-read): during a run or an approach;
    wK   the Kth register write (FC 0x10) that follows a run (100 exchanges or more
         since the write before; the writes at connection follow one): the emulator's
         dials set for the next run, so the run before has ended and the next not begun.
"""
import select
import socket
import sys


def main():
    up = int(sys.argv[1])
    holds = [(h[0], int(h[1:])) for h in sys.argv[2:]]
    ls = socket.socket()
    ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    ls.bind(("127.0.0.1", 0))
    ls.listen(1)
    print("port %d" % ls.getsockname()[1], flush=True)
    c, _ = ls.accept()
    u = socket.create_connection(("127.0.0.1", up))
    for x in (c, u):
        x.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    buf, nreq, count, since_write = b"", 0, {"r": 0, "x": 0, "w": 0}, 0
    while True:
        r, _, _ = select.select([c, u], [], [], 60)
        if not r:
            break
        if u in r:
            d = u.recv(65536)
            if not d:
                break
            c.sendall(d)
        if c in r:
            d = c.recv(65536)
            if not d:
                break
            buf += d
            while len(buf) >= 8 and len(buf) >= 6 + (buf[4] << 8 | buf[5]):
                n = 6 + (buf[4] << 8 | buf[5])
                nreq += 1
                count["r"] = nreq
                fc = buf[7]
                kind = ""
                if fc == 0x17:
                    count["x"] += 1
                    since_write += 1
                    kind = "x"
                elif fc == 0x10:
                    if since_write >= 100:
                        count["w"] += 1
                        kind = "w"
                    since_write = 0
                if holds and holds[0][0] == "r" and nreq == holds[0][1]:
                    kind = "r"
                if holds and kind == holds[0][0] and count[kind] == holds[0][1]:
                    holds.pop(0)
                    print("held %d" % nreq, flush=True)
                    if sys.stdin.readline().strip() != "go":
                        sys.exit(1)
                u.sendall(buf[:n])
                buf = buf[n:]


if __name__ == "__main__":
    main()
