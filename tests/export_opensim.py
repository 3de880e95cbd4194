#!/usr/bin/env python3
"""kneebench export --target opensim (kneebench-export(1)).

- The ForceSet passes xmllint and holds one ExpressionBasedCoordinateForce on the named
  coordinate.
- Its Lepton expression, parsed and evaluated here by an evaluator of our own (Python
  floats, math.tanh etc.: nothing shared with the generator), equals the C target of the
  same export (latch fixed, so stateless) on a grid of q and qdot, to 1e-12 relative to
  max(|M|, 1e-6 of the grid's largest |M|). Both latch values, both models, both signs.
- A stateful model (no --latch) is refused: exit 2, and the message says what is
  stateful (the latch) and what would do (--latch, a plugin, mujoco).

export_opensim.py --check DIR SIGN: the same check on an export already in DIR (the
opensim and the c target of one stateless model, e.g. an extended one with the latch
fixed: tests/export_extended.sh).
"""
import math, os, re, subprocess, sys, tempfile, xml.etree.ElementTree as ET

SRC = os.environ.get("KB_SRCDIR", "..")
CC = os.environ.get("CC", "cc")


def tokens(s):
    for m in re.finditer(r"\s*(?:(\d+\.?\d*(?:[eE][-+]?\d+)?)|([A-Za-z_]\w*)|(.))", s):
        num, name, op = m.groups()
        if num:
            yield ("num", float(num))
        elif name:
            yield ("name", name)
        elif op and not op.isspace():
            yield ("op", op)
    yield ("end", None)


class Lepton:
    """Recursive descent over Lepton's infix grammar: + - * / ^, unary minus, f(x)."""
    FN = {"tanh": math.tanh, "sqrt": math.sqrt, "sin": math.sin, "cos": math.cos, "exp": math.exp,
          "cosh": math.cosh, "sinh": math.sinh, "abs": abs}

    def __init__(self, text):
        self.t = list(tokens(text))
        self.i = 0

    def peek(self):
        return self.t[self.i]

    def take(self):
        self.i += 1
        return self.t[self.i - 1]

    def parse(self):
        e = self.sum()
        if self.peek()[0] != "end":
            raise SyntaxError(f"trailing {self.peek()}")
        return e

    def sum(self):
        e = self.prod()
        while self.peek() in (("op", "+"), ("op", "-")):
            op, r = self.take()[1], self.prod()
            e = (lambda a, b: lambda v: a(v) + b(v))(e, r) if op == "+" else (lambda a, b: lambda v: a(v) - b(v))(e, r)
        return e

    def prod(self):
        e = self.unary()
        while self.peek() in (("op", "*"), ("op", "/")):
            op, r = self.take()[1], self.unary()
            e = (lambda a, b: lambda v: a(v) * b(v))(e, r) if op == "*" else (lambda a, b: lambda v: a(v) / b(v))(e, r)
        return e

    def unary(self):
        if self.peek() == ("op", "-"):
            self.take()
            a = self.unary()
            return lambda v: -a(v)
        return self.power()

    def power(self):
        e = self.atom()
        if self.peek() == ("op", "^"):
            self.take()
            r = self.unary()
            return lambda v: e(v) ** r(v)
        return e

    def atom(self):
        kind, val = self.take()
        if kind == "num":
            return lambda v: val
        if kind == "op" and val == "(":
            e = self.sum()
            assert self.take() == ("op", ")")
            return e
        if kind == "name" and self.peek() == ("op", "("):
            self.take()
            a = self.sum()
            assert self.take() == ("op", ")")
            f = self.FN[val]
            return lambda v: f(a(v))
        if kind == "name":
            if val not in ("q", "qdot"):
                raise SyntaxError(f"unknown variable {val}")
            return lambda v: v[val]
        raise SyntaxError(f"unexpected {kind} {val}")


def run(*cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


GRID = [(math.radians(th), math.radians(r)) for th in (-1, 0, 0.08, 0.1, 0.12, 0.3, 1, 5, 20, 45, 65)
        for r in (-300, -40, -3, -0.2, 0, 0.2, 3, 40, 300)]


def check_dir(d, sign, grid, what):
    """The ForceSet in d against the C target beside it on a grid of (theta, thetadot)."""
    x = os.path.join(d, "knee_forceset.xml")
    lint = run("xmllint", "--noout", x)
    if lint.returncode:
        print("FAIL xmllint", x, lint.stderr)
        return False
    root = ET.parse(x).getroot()
    forces = root.findall("./ForceSet/objects/ExpressionBasedCoordinateForce")
    if len(forces) != 1 or forces[0].findtext("coordinate") != "knee_angle_r":
        print("FAIL: expected one ExpressionBasedCoordinateForce on knee_angle_r")
        return False
    f = Lepton(forces[0].findtext("expression")).parse()
    exe = os.path.join(d, "h")
    run(CC, "-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2", "-DSTATELESS", "-I" + d, "-o",
        exe, os.path.join(SRC, "tests", "export_harness.c"), os.path.join(d, "knee.c"), "-lm", check=True)
    # the grid is in knee flexion; q = theta / sign (no offset here)
    qs = [(th / float(sign), r / float(sign)) for th, r in grid]
    out = run(exe, "eval", sign, "0", input="".join(f"{q!r} {qd!r} 0\n" for q, qd in qs), check=True)
    mc = [float(s) for s in out.stdout.split()]
    ml = [f({"q": q, "qdot": qd}) for q, qd in qs]
    top = max(abs(m) for m in mc)
    err = max(abs(a - b) / max(abs(b), 1e-6 * top) for a, b in zip(ml, mc))
    ok = err <= 1e-12 and len(mc) == len(grid) and top > 1
    print(f"{what}: {len(mc)} points, Lepton vs C {err:.2e} "
          f"(tolerance 1e-12), |M| up to {top:.1f} N*m, expression {len(forces[0].findtext('expression'))} "
          f"chars{'' if ok else '  FAIL'}")
    return ok


def main():
    t = tempfile.mkdtemp(prefix="kb-export-osim.")
    h5 = os.path.join(t, "c.h5")
    run("./kneebench-profile", "--out", os.path.join(t, "p"), check=True)
    run("./kneebench-frame", "--generate", h5, "--plan", os.path.join(t, "p", "profiles.h5"), check=True)
    run("./kneebench-identify", "-q", "--save", h5, check=True)
    fails = 0
    grid = GRID
    for model in ("4phase", "2phase"):
        for latch in ("0", "1"):
            for sign in ("1", "-1"):
                d = os.path.join(t, f"{model}-{latch}-{sign}")
                opts = ["--model", model, "--dial", "F090E090", "--latch", latch, "--angle-sign", sign,
                        "--coordinate", "knee_angle_r"]
                for tgt in ("opensim", "c"):
                    run("./kneebench-export", h5, "-q", *opts, "--target", tgt, "--out", d, check=True)
                fails += not check_dir(d, sign, grid, f"{model} latch {latch} sign {sign:>2}")
    r = run("./kneebench-export", h5, "--model", "4phase", "--dial", "F090E090", "--target", "opensim", "--out",
            os.path.join(t, "stateful"))
    msg = r.stderr.strip()
    print(f"stateful 4phase to opensim: exit {r.returncode}: {msg[:160]}...")
    if r.returncode != 2 or "stateful" not in msg or "--latch" not in msg or os.path.exists(
            os.path.join(t, "stateful", "knee_forceset.xml")):
        print("FAIL: the stateful model was not refused clearly")
        fails += 1
    subprocess.run(["rm", "-rf", t])
    return 1 if fails else 0


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--check":
        sys.exit(0 if check_dir(sys.argv[2], sys.argv[3], GRID, os.path.basename(sys.argv[2])) else 1)
    sys.exit(main())
