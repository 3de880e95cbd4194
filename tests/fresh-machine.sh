#!/bin/bash
# fresh-machine — the README's promise checked: on a minimal Debian 12 with nothing else
# installed, a clone with ../shared beside it passes `./quickstart check`.
#
#   tests/fresh-machine.sh [COMMAND...]     (as root; default COMMAND: ./quickstart check)
#
# Builds a `debootstrap --variant=minbase bookworm` root (cached as a tarball and reused:
# $KB_FRESH_CACHE, default $XDG_CACHE_HOME/kneebench or /var/cache/kneebench; delete
# the tarball to rebuild it), unpacks a new copy of it, clones the current commit of
# this tree into it as /srv/ci/kneebench with a read-only copy of ../shared beside it,
# as CI gets them, and runs COMMAND there as root in a chroot, with the host's
# resolv.conf and CA bundle (the package registries may sit behind a TLS proxy). It
# prints what COMMAND prints (ending in the suite's "N passed, N failed") and exits
# with COMMAND's status. Uncommitted changes are not in the clone: commit first.
#
# Not part of `make check` (it downloads and installs several hundred MB of packages
# and takes tens of minutes). Run it for every change of dependencies (HACKING.md).
# Downloaded .deb files are kept in the cache ($KB_FRESH_CACHE/apt-archives) so a rerun
# downloads less; the package lists are fetched anew each time. KB_FRESH_KEEP=1 keeps
# the unpacked root (its path is printed) for a look after the run.
set -euo pipefail
[ "$(id -u)" -eq 0 ] || { echo "fresh-machine: must run as root (debootstrap, chroot, mount)" >&2; exit 2; }

TOP=$(cd "$(dirname "$0")/.." && pwd)
SHARED=$(cd "$TOP/../shared" 2>/dev/null && pwd -P) ||
    { echo "fresh-machine: no ../shared beside $TOP" >&2; exit 2; }
[ -n "${XDG_CACHE_HOME:-}" ] && CACHE_DEFAULT=$XDG_CACHE_HOME/kneebench || CACHE_DEFAULT=/var/cache/kneebench
CACHE=${KB_FRESH_CACHE:-$CACHE_DEFAULT}
MIRROR=http://deb.debian.org/debian
TARBALL=$CACHE/bookworm-minbase.tar.gz
[ $# -gt 0 ] || set -- ./quickstart check

say() { echo "fresh-machine: $*" >&2; }
die() { say "$*"; exit 2; }

# build_root: debootstrap a minimal bookworm into a scratch folder and keep it as the
# tarball. The apt sources are those of a Debian 12 installation (main, updates,
# security), so the root gets the same package versions as a freshly installed machine.
build_root() {
    command -v debootstrap >/dev/null || {
        say "installing debootstrap"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq debootstrap >/dev/null
    }
    local tmp
    tmp=$(mktemp -d "$CACHE/root.XXXXXX")
    say "debootstrap --variant=minbase bookworm (once; cached in $TARBALL)"
    debootstrap --variant=minbase bookworm "$tmp/root" "$MIRROR" >"$tmp/debootstrap.log" 2>&1 ||
        { tail -20 "$tmp/debootstrap.log" >&2; die "debootstrap failed (log: $tmp/debootstrap.log)"; }
    cat >"$tmp/root/etc/apt/sources.list" <<EOF
deb $MIRROR bookworm main
deb $MIRROR bookworm-updates main
deb http://deb.debian.org/debian-security bookworm-security main
EOF
    rm -rf "$tmp/root/var/cache/apt/archives/"*.deb "$tmp/root/var/lib/apt/lists/"*_*
    tar -C "$tmp/root" --numeric-owner -czf "$tmp/root.tar.gz" .
    mv "$tmp/root.tar.gz" "$TARBALL"
    rm -rf --one-file-system "$tmp"
}

# The chroot's mounts, in mount order; unmounted in reverse on any exit.
MOUNTED=()
WORK=
cleanup() {
    local i
    for ((i = ${#MOUNTED[@]} - 1; i >= 0; i--)); do
        umount "${MOUNTED[i]}" 2>/dev/null || umount -l "${MOUNTED[i]}" 2>/dev/null || true
    done
    [ -n "$WORK" ] || return 0
    if grep -q " $WORK/" /proc/mounts; then
        say "still mounted under $WORK, not removing it"
    elif [ "${KB_FRESH_KEEP:-0}" = 1 ]; then
        say "root kept: $WORK/root"
    else
        # --one-file-system: never follow a mount into the host, whatever happened above.
        rm -rf --one-file-system "$WORK"
    fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

mount_in() { # TYPE SOURCE TARGET [OPTIONS]
    mkdir -p "$3"
    if [ "$1" = bind ]; then
        mount --bind "$2" "$3"
    else
        mount -t "$1" ${4:+-o "$4"} "$2" "$3"
    fi
    MOUNTED+=("$3")
}

mkdir -p "$CACHE/apt-archives/partial"
[ -f "$TARBALL" ] || build_root

COMMIT=$(git -C "$TOP" rev-parse HEAD)
[ -z "$(git -C "$TOP" status --porcelain --untracked-files=no)" ] ||
    say "note: uncommitted changes in $TOP are not tested (clone of $COMMIT)"

WORK=$(mktemp -d "${KB_FRESH_WORK:-/var/tmp}/kneebench-fresh.XXXXXX")
R=$WORK/root
mkdir "$R"
say "unpacking the minimal root into $R"
tar -C "$R" --numeric-owner -xzf "$TARBALL"
chmod 1777 "$R/tmp"

# The tree as CI gets it: a fresh clone of the commit, shared/ copied beside it without
# write bits. The host's git makes the clone; the root has no git (minbase).
mkdir -p "$R/srv/ci"
git clone -q --no-hardlinks --no-checkout "$TOP" "$R/srv/ci/kneebench"
git -C "$R/srv/ci/kneebench" checkout -q --detach "$COMMIT"
cp -a "$SHARED" "$R/srv/ci/shared"
chmod -R a-w "$R/srv/ci/shared"

cp -L /etc/resolv.conf "$R/etc/resolv.conf"
# The host's CA bundle beside the root's own (which ca-certificates may rewrite): npm
# reads it through NODE_EXTRA_CA_CERTS.
cp -L /etc/ssl/certs/ca-certificates.crt "$R/etc/host-ca-bundle.crt"
# The host's apt settings for a TLS proxy or stale mirror dates, if any, are not copied:
# the root talks to the mirror as a fresh installation does.

mount_in proc proc "$R/proc"
mount_in bind /sys "$R/sys"
mount_in bind /dev "$R/dev"
mount_in bind /dev/pts "$R/dev/pts"
mount_in tmpfs tmpfs "$R/dev/shm" mode=1777
mount_in bind "$CACHE/apt-archives" "$R/var/cache/apt/archives"

say "running '$*' in the minimal Debian 12 root (commit ${COMMIT:0:12})"
rc=0
chroot "$R" /usr/bin/env -i HOME=/root TERM="${TERM:-dumb}" LANG=C.UTF-8 CI=true \
    PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    NODE_EXTRA_CA_CERTS=/etc/host-ca-bundle.crt DEBIAN_FRONTEND=noninteractive \
    /bin/bash -c 'cd /srv/ci/kneebench && exec "$@"' fresh-machine "$@" </dev/null || rc=$?
# The suite's logs outlive the root (a failure's log is what one needs next).
if [ -d "$R/srv/ci/kneebench/build/tests/logs" ]; then
    rm -rf "$CACHE/logs" && cp -r "$R/srv/ci/kneebench/build/tests/logs" "$CACHE/logs" &&
        say "the tests' logs: $CACHE/logs"
fi
# What the root ended up with, for the record (Debian 12's own Node.js, not the host's).
chroot "$R" /bin/sh -c 'echo "fresh-machine: in the root: node $(node --version 2>&1), $(chromium --version 2>/dev/null), $(python3 -c "import pymodbus; print(\"pymodbus\", pymodbus.__version__)" 2>&1)"' </dev/null >&2 || true
say "'$*' exited $rc"
exit "$rc"
