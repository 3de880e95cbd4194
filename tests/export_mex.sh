#!/bin/sh
# kneebench export --target mex: the gateway builds with GNU Octave's mkoctfile --mex and
# its outputs (moment, latch derivative, Jacobians at the knee and at the piston, the
# latch step) equal the C target's on a grid of knee states (max relative difference
# 1e-14 per row; they are the same compiled functions, so 0 is expected).
# Needs octave and liboctave-dev (debian-packages); skips only when mkoctfile is absent.
set -eu
command -v mkoctfile >/dev/null 2>&1 || { echo "skip: mkoctfile not found (Debian: octave liboctave-dev)"; exit 77; }
command -v octave-cli >/dev/null 2>&1 || { echo "skip: octave-cli not found (Debian: octave)"; exit 77; }
. "${KB_SRCDIR:-..}/tests/export_lib.sh"
campaign
d=$T/mex
./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target mex --out "$d" >/dev/null
./kneebench-export "$T/c.h5" -q --model 4phase --dial F090E090 --target c-complex --out "$d" >/dev/null
$CC $STRICT -I"$d" -o "$d/h" "$SRC/tests/export_harness.c" "$d/knee.c" "$d/knee_cs.c" -lm
"$d/h" grid "$d"
(cd "$d" && nice mkoctfile --mex -o knee_mex.mex knee_mex.c knee.c >"$d/build.log" 2>&1) || { cat "$d/build.log"; echo "FAIL: mkoctfile"; exit 1; }
cd "$d"
cat >check.m <<'OCT'
1; % a script file, not a function file
function e = rel(a, b)
  e = max(max(abs(a - b), [], 1) ./ max(max(abs(b), [], 1), realmin));
end
fail = 0;
for level = {"joint", "piston"}
  R = load([level{1} ".txt"]); nin = 4; nout = 2; n = rows(R);
  u = R(:, 1:nin)';
  if strcmp(level{1}, "joint") [y, J] = knee_mex(u); else [y, J] = knee_mex(u, "piston"); end
  Jc = permute(reshape(R(:, nin + nout + 1:end)', nin, nout, n), [2 1 3]);
  ey = rel(y', R(:, nin + 1:nin + nout)); eJ = rel(reshape(J, nout * nin, n)', reshape(Jc, nout * nin, n)');
  printf("%s: %d points, outputs differ by %.2e, Jacobians by %.2e (relative, tolerance 1e-14)\n", level{1}, n, ey, eJ);
  fail = fail || !(ey <= 1e-14 && eJ <= 1e-14) || n < 100;
end
R = load("joint.txt"); s = load("step.txt");
L = knee_mex(R(:, 1:4)', "step", 1 / 361.4);
es = max(abs(L(:) - s(:)));
printf("latch step: %d points differ by %.2e (tolerance 1e-14)\n", numel(s), es);
fail = fail || !(es <= 1e-14);
try
  knee_mex(ones(3, 2)); printf("FAIL: a 3-row input was accepted\n"); fail = 1;
catch err
  printf("bad input refused: %s\n", err.message);
end
if fail
  error("export_mex: FAIL");
end
OCT
# Octave 7.3 prints "ignoring const execution_exception& while preparing to exit" at
# every exit here; it is not ours, so it is filtered from the log.
rc=0
octave-cli --no-gui --norc --quiet check.m 2>oct.err || rc=$?
grep -v "ignoring const execution_exception" oct.err >&2 || true
exit $rc
