#!/usr/bin/python3
"""Clients of kneebenchd's status socket for tests/status_socket.sh.

  status_clients.py ask SOCK HEXBYTES    send the bytes (hex), then read the answer
                                         until EOF (at most 5 s); prints it; exit 3 when
                                         the connection itself is refused (permissions)
  status_clients.py slow SOCK N SECONDS  N clients that each send a request's first
                                         bytes one every 0.18 s and never finish it,
                                         reconnecting when dropped, for SECONDS; prints
                                         "ready" once all N are connected

Every wait is bounded.
"""
import socket
import sys
import threading
import time


def ask(path, data):
    s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    s.settimeout(5)
    try:
        s.connect(path)
    except (PermissionError, ConnectionRefusedError, FileNotFoundError) as e:
        print("connect: %s" % e)
        return 3
    s.sendall(data)
    out = b""
    end = time.monotonic() + 5
    while time.monotonic() < end:
        try:
            b = s.recv(4096)
        except socket.timeout:
            break
        if not b:
            break
        out += b
    sys.stdout.write(out.decode(errors="replace"))
    return 0


def slow_one(path, end, connected):
    first = True
    while time.monotonic() < end:
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.settimeout(1)
        try:
            s.connect(path)
        except OSError:
            time.sleep(0.05)  # the daemon's backlog is full: try again, bounded by end
            continue
        if first:
            connected.release()
            first = False
        try:
            for c in b"status json":  # a prefix of a real request, never its newline
                if time.monotonic() >= end:
                    break
                s.send(bytes([c]))
                time.sleep(0.18)
            while time.monotonic() < end:  # then hold the connection, silent
                try:
                    if not s.recv(64):
                        break  # dropped by the daemon: come back
                except socket.timeout:
                    continue
        except OSError:
            pass
        s.close()


def slow(path, n, seconds):
    end = time.monotonic() + seconds
    connected = threading.Semaphore(0)
    ts = [threading.Thread(target=slow_one, args=(path, end, connected), daemon=True)
          for _ in range(n)]
    for t in ts:
        t.start()
    for _ in range(n):
        if not connected.acquire(timeout=10):
            print("not all slow clients connected")
            return 1
    print("ready", flush=True)
    for t in ts:
        t.join()
    return 0


if __name__ == "__main__":
    if sys.argv[1] == "ask":
        sys.exit(ask(sys.argv[2], bytes.fromhex(sys.argv[3])))
    if sys.argv[1] == "slow":
        sys.exit(slow(sys.argv[2], int(sys.argv[3]), float(sys.argv[4])))
    sys.exit("usage: status_clients.py ask|slow ...")
