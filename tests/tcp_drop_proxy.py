#!/usr/bin/python3
"""TCP proxy that drops the link on demand, for tests/fault_link_drop.sh.

usage: tcp_drop_proxy.py UPSTREAM_PORT TRIGGER_FILE
Listens on 127.0.0.1 (a free port, printed as "port N" once listening), forwards each
client to 127.0.0.1:UPSTREAM_PORT. When TRIGGER_FILE appears it resets the current
connections (RST, as a pulled cable or a rebooted switch looks to the peers), removes
the file and goes on accepting: the frame behind it never notices anything but a
client that went away. Stops when stdin closes or after 120 s (bounded).
"""
import os, select, socket, struct, sys, time

up_port, trigger = int(sys.argv[1]), sys.argv[2]
ls = socket.socket()
ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
ls.bind(("127.0.0.1", 0))
ls.listen(4)
print("port %d" % ls.getsockname()[1], flush=True)
pairs = {}  # socket -> its peer
drops = 0
t_end = time.monotonic() + 120


def reset(s):
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    except OSError:
        pass
    s.close()


while time.monotonic() < t_end:
    r, _, _ = select.select([ls, sys.stdin] + list(pairs), [], [], 0.01)
    if sys.stdin in r and not sys.stdin.read(1):
        break
    if os.path.exists(trigger):
        for s in list(pairs):
            reset(s)
        pairs.clear()
        os.unlink(trigger)
        drops += 1
        print("dropped", flush=True)
        continue
    for s in r:
        if s is ls:
            c, _ = ls.accept()
            u = socket.create_connection(("127.0.0.1", up_port))
            for x in (c, u):
                x.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            pairs[c], pairs[u] = u, c
        elif s in pairs:
            try:
                data = s.recv(65536)
            except OSError:
                data = b""
            peer = pairs.get(s)
            if not data:
                s.close()
                pairs.pop(s, None)
                if peer is not None:
                    peer.close()
                    pairs.pop(peer, None)
            else:
                peer.sendall(data)
