# Shared by the export tests (sourced): a campaign with saved models, made quickly
# with the frame emulator (27 runs, the default world) and kneebench identify.
# Sets T (a private temporary directory, removed on exit), SRC, CC, STRICT.
T=$(mktemp -d "${TMPDIR:-/tmp}/kb-export.XXXXXX")
trap 'rm -rf "$T"' EXIT
SRC=${KB_SRCDIR:-..}
CC=${CC:-cc}
STRICT="-std=c99 -Wall -Wextra -pedantic -Werror -O2"
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
campaign() {
    ./kneebench-profile --out "$T/p" >/dev/null 2>&1
    ./kneebench-frame --generate "$T/c.h5" --plan "$T/p/profiles.h5" 2>/dev/null
    ./kneebench-identify -q --save "$T/c.h5" >/dev/null
}
# export_to DIR MODEL DIAL [OPTIONS...]: the C target, its complex twin and the reference
export_to() {
    d=$1 m=$2 s=$3
    shift 3
    ./kneebench-export "$T/c.h5" -q --model "$m" --dial "$s" --target c --out "$d" --reference "$d/ref.csv" "$@" >/dev/null
    ./kneebench-export "$T/c.h5" -q --model "$m" --dial "$s" --target c-complex --out "$d" "$@" >/dev/null
}
# mex_check DIR NIN NOUT step|nostep: the gateway in DIR (knee_mex.mex, built) against the
# C target's grid (export_harness grid: joint.txt, piston.txt, step.txt) in GNU Octave;
# "step": also the latch step, "nostep": 'step' must be refused (more states than the latch).
mex_check() {
    (cd "$1" && mex_check_in "$2" "$3" "$4")
}
mex_check_in() {
    cat >check.m <<OCT
1; % a script file, not a function file
function e = rel(a, b)
  e = max(max(abs(a - b), [], 1) ./ max(max(abs(b), [], 1), realmin));
end
fail = 0; nin = $1; nout = $2; step = strcmp("$3", "step");
for level = {"joint", "piston"}
  R = load([level{1} ".txt"]); n = rows(R);
  u = R(:, 1:nin)';
  if strcmp(level{1}, "joint") [y, J] = knee_mex(u); else [y, J] = knee_mex(u, "piston"); end
  Jc = permute(reshape(R(:, nin + nout + 1:end)', nin, nout, n), [2 1 3]);
  ey = rel(y', R(:, nin + 1:nin + nout)); eJ = rel(reshape(J, nout * nin, n)', reshape(Jc, nout * nin, n)');
  printf("%s: %d points, outputs differ by %.2e, Jacobians by %.2e (relative, tolerance 1e-14)\n", level{1}, n, ey, eJ);
  fail = fail || !(ey <= 1e-14 && eJ <= 1e-14) || n < 100;
end
R = load("joint.txt"); s = load("step.txt");
if step
  L = knee_mex(R(:, 1:nin)', "step", 1 / 361.4);
  es = max(abs(L(:) - s(:)));
  printf("latch step: %d points differ by %.2e (tolerance 1e-14)\n", numel(s), es);
  fail = fail || !(es <= 1e-14);
else
  try
    knee_mex(R(1:2, 1:nin)', "step", 1 / 361.4); printf("FAIL: 'step' with more states than the latch\n"); fail = 1;
  catch err
    printf("'step' refused: %s\n", err.message);
  end
end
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
    return $rc
}
# shank_model FILE: the MJCF pendulum the MuJoCo tests drive with knee_actuator.xml.
shank_model() {
    # Winter-like shank and foot of a 75 kg, 1.75 m subject: shank 0.0465 M = 3.5 kg, length
    # 0.246 H = 0.43 m, centre of mass 0.433 from the knee; foot 0.0145 M = 1.1 kg.
cat >"$1" <<'XML'
<mujoco model="shank pendulum">
  <option timestep="0.00005" gravity="0 0 -9.81"/>
  <worldbody>
    <body name="thigh" pos="0 0 1">
      <body name="shank">
        <joint name="knee" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.43" size="0.035" mass="3.5"/>
        <body name="foot" pos="0 0 -0.43">
          <geom type="box" pos="0.05 0 -0.04" size="0.1 0.04 0.03" mass="1.1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <include file="knee_actuator.xml"/>
</mujoco>
XML
}
