# Shared by the script tests that draw their data from a seed (sourced, POSIX sh).
# Sets T (a private temporary directory, removed on exit, so a test run by hand leaves
# nothing behind), PY (Debian's python3, which has h5py and numpy, when there is one)
# and SEED (KB_SEED, or drawn; printed so a failure can be rerun with KB_SEED=...).
T=$(mktemp -d "${TMPDIR:-/tmp}/kb-test.XXXXXX")
trap 'rm -rf "$T"' EXIT
PY=python3
[ -x /usr/bin/python3 ] && PY=/usr/bin/python3
SEED=${KB_SEED:-$(od -An -N2 -tu2 /dev/urandom | tr -d ' ')}
echo "seed $SEED"
