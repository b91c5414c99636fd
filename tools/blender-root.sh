#!/usr/bin/env bash
# Debian 13 (trixie) root holding a real Blender (4.3.2, Python 3.13), for the
# second test tier (`make test-blender`). Needs root; installs debootstrap on
# the host with apt-get when it is missing.
#
#   tools/blender-root.sh ensure        build the root unless it is healthy
#   tools/blender-root.sh check         exit 0 when the root is healthy
#   tools/blender-root.sh run [OPTS] -- CMD [ARGS...]
#                                       run CMD inside the root, return its status
#       --bind HOST:GUEST     bind-mount HOST (read-write) at GUEST inside
#       --ro-bind HOST:GUEST  same, read-only
#       --env NAME=VALUE      set a variable for CMD (the environment is cleared)
#       --chdir DIR           working directory inside the root
#       --network             keep the host's network (default: loopback only)
#   tools/blender-root.sh clean-mounts  unmount whatever a killed run left
#   tools/blender-root.sh path          print the root's location
#   tools/blender-root.sh destroy       remove the root
#
# The root lives outside the repository: $TRAPEZE_BLENDER_ROOT, default
# /var/cache/trapeze/trixie-root. The mirror is the one the host's own apt
# sources name (override: $TRAPEZE_DEBIAN_MIRROR).
#
# Mounts. Every command that runs inside the root (debootstrap's second stage,
# apt-get, Blender) runs in its own mount and PID namespace (unshare): /proc,
# /dev, /dev/pts, /dev/shm, /sys, a fresh /tmp and the requested binds exist
# only in that namespace, so they disappear when the command ends, however it
# ends (even by SIGKILL), and so does every process it started (Xvfb
# included). Nothing is mounted in the host's namespace. `clean-mounts` (run
# first by every subcommand) removes mounts under the cache that an older
# version of this script, or a debootstrap run outside a namespace, left.
#
# Health. The root is healthy when its stamp file equals the stamp this script
# would write (suite, variant, package list, format version), /usr/bin/blender
# exists and `blender --version` runs inside it. A new root is built beside the
# old one (<root>.new), verified, stamped and only then moved into place, so an
# interrupted build leaves at most a <root>.new that the next run deletes.
set -euo pipefail

ROOT=${TRAPEZE_BLENDER_ROOT:-/var/cache/trapeze/trixie-root}
SUITE=trixie
VARIANT=minbase
# blender, xvfb, xauth, imagemagick: the tier itself. libegl1, libegl-mesa0,
# libgl1-mesa-dri, libglx-mesa0: Mesa's software OpenGL/EGL (llvmpipe) for the
# UI under Xvfb and for Workbench/EEVEE renders. python3-numpy: Debian's
# blender neither depends on nor recommends it, but Blender's own scripts and
# ours need it (numpy 2.2). ca-certificates: apt over https mirrors. procps:
# ps, for looking inside while debugging.
PACKAGES=(blender xvfb xauth imagemagick
          libegl1 libegl-mesa0 libgl1-mesa-dri libglx-mesa0
          python3-numpy ca-certificates procps)
FORMAT=2
STAMP_NAME=.trapeze-root-stamp

log() { printf 'blender-root: %s\n' "$*" >&2; }
die() { log "error: $*"; exit 2; }

[ "$(id -u)" = 0 ] || die "needs root (debootstrap, chroot and mount do)"

expected_stamp() {
    printf 'format=%s\nsuite=%s\nvariant=%s\npackages=%s\n' \
        "$FORMAT" "$SUITE" "$VARIANT" "${PACKAGES[*]}"
}

# The Debian mirror named by the host's apt sources (deb822 .sources files
# first, then one-line .list files), or $TRAPEZE_DEBIAN_MIRROR. No mirror is
# written here: a host without one must say which to use.
host_mirror() {
    if [ -n "${TRAPEZE_DEBIAN_MIRROR:-}" ]; then
        echo "$TRAPEZE_DEBIAN_MIRROR"; return
    fi
    local f uri
    for f in /etc/apt/sources.list.d/*.sources; do
        [ -f "$f" ] || continue
        uri=$(awk 'tolower($1)=="uris:" {for (i=2;i<=NF;i++) print $i}' "$f" |
              grep -E '/debian/?$' | head -n1 || true)
        if [ -n "$uri" ]; then echo "${uri%/}"; return; fi
    done
    for f in /etc/apt/sources.list /etc/apt/sources.list.d/*.list; do
        [ -f "$f" ] || continue
        uri=$(awk '$1=="deb" {for (i=2;i<=NF;i++) if ($i ~ /^[a-z]+:\/\//) {print $i; break}}' "$f" |
              grep -E '/debian/?$' | head -n1 || true)
        if [ -n "$uri" ]; then echo "${uri%/}"; return; fi
    done
    die "no Debian mirror found: the host's apt sources (/etc/apt/sources.list, /etc/apt/sources.list.d/*.list or *.sources) name none ending in /debian; set TRAPEZE_DEBIAN_MIRROR to the mirror's URL"
}

# Mount points at or under $1 in this namespace, deepest first.
mounts_under() {
    local base; base=$(realpath -m "$1")
    awk -v b="$base" '{ p=$5; gsub(/\\040/, " ", p);
                        if (p == b || index(p, b "/") == 1) print p }' \
        /proc/self/mountinfo | awk '{ print length($0) "\t" $0 }' |
        sort -rn | cut -f2-
}

clean_mounts() {
    local dir m left
    for dir in "$ROOT" "$ROOT.new"; do
        while IFS= read -r m; do
            [ -n "$m" ] || continue
            log "unmounting stale $m"
            umount "$m" 2>/dev/null || umount -l "$m" || true
        done < <(mounts_under "$dir")
    done
    left=$(mounts_under "$ROOT"; mounts_under "$ROOT.new")
    [ -z "$left" ] || die "could not unmount: $left"
}

# rm -rf a root, refusing while anything is mounted under it.
remove_tree() {
    local dir=$1
    [ -e "$dir" ] || return 0
    case "$dir" in /|/usr|/var|/var/cache|/home|/root|"") die "refusing to remove '$dir'";; esac
    [ -z "$(mounts_under "$dir")" ] || die "mounts remain under $dir"
    rm -rf --one-file-system -- "$dir"
}

# Run "$@" chrooted into root $1 inside fresh mount+PID namespaces.
# Options before "--": --bind/--ro-bind/--env/--chdir (see the header).
# The network stays the host's only with --network (the build's apt-get needs
# it); otherwise the command gets its own network namespace with only a
# loopback, so parallel runs' X servers (whose abstract sockets are per
# network namespace) never collide and tests cannot reach the network.
in_root() {
    local root=$1; shift
    local net=--net
    if [ "${1:-}" = --network ]; then net=; shift; fi
    in_child unshare --mount --pid --fork --kill-child=SIGKILL --propagation private $net \
        -- "$0" __inner "$root" "$@"
}

# Run "$@" as a background child and wait for it, so that a signal reaches
# the trap below at once (bash defers traps while a foreground child runs);
# the trap kills the child, whose namespace dies with it.
CHILD=
in_child() {
    "$@" 0<&0 &
    CHILD=$!
    local rc=0
    wait "$CHILD" || rc=$?
    CHILD=
    return $rc
}
on_signal() {
    trap - INT TERM HUP
    if [ -n "$CHILD" ]; then kill -TERM "$CHILD" 2>/dev/null || true; wait "$CHILD" 2>/dev/null || true; fi
    log "interrupted by SIG$1"
    exit $((128 + $2))
}
trap 'on_signal INT 2' INT
trap 'on_signal TERM 15' TERM
trap 'on_signal HUP 1' HUP

# Inside the new namespaces (PID 1 there). Mounts, then chroots.
inner() {
    local root=$1; shift
    local binds=() envs=() chdir=/ spec host guest mode
    while [ $# -gt 0 ]; do
        case "$1" in
            --bind) binds+=("rw:$2"); shift 2;;
            --ro-bind) binds+=("ro:$2"); shift 2;;
            --env) envs+=("$2"); shift 2;;
            --chdir) chdir=$2; shift 2;;
            --) shift; break;;
            *) die "unknown option $1";;
        esac
    done
    [ $# -gt 0 ] || die "no command given"
    mount --make-rprivate /
    if command -v ip >/dev/null; then ip link set lo up 2>/dev/null || true; fi
    mkdir -p "$root/proc" "$root/dev" "$root/sys" "$root/tmp"
    mount -t proc -o nosuid,nodev,noexec proc "$root/proc"
    mount --bind /dev "$root/dev"
    mount --bind /dev/pts "$root/dev/pts"
    mount -t tmpfs -o mode=1777,nosuid,nodev tmpfs "$root/dev/shm"
    mount --bind /sys "$root/sys"
    mount -o remount,bind,ro "$root/sys"
    mount -t tmpfs -o mode=1777,size=8g tmpfs "$root/tmp"
    for spec in "${binds[@]}"; do
        mode=${spec%%:*}; spec=${spec#*:}
        host=${spec%%:*}; guest=${spec#*:}
        [ -e "$host" ] || die "bind source $host does not exist"
        if [ -d "$host" ]; then mkdir -p "$root$guest"; else mkdir -p "$(dirname "$root$guest")"; touch "$root$guest"; fi
        mount --bind "$host" "$root$guest"
        [ "$mode" = rw ] || mount -o remount,bind,ro "$root$guest"
    done
    # Not exec: PID 1 of the namespace stays this shell, which reaps and
    # returns the command's status; when it exits the kernel kills the rest.
    local rc=0
    chroot "$root" /usr/bin/env -i \
        PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
        HOME=/tmp/home LANG=C.UTF-8 TERM="${TERM:-dumb}" \
        DEBIAN_FRONTEND=noninteractive \
        "${envs[@]}" /bin/sh -c 'mkdir -p "$HOME" && cd "$0" && exec "$@"' "$chdir" "$@" || rc=$?
    return $rc
}

healthy() {
    local root=$1
    [ -f "$root/$STAMP_NAME" ] || { log "no stamp in $root"; return 1; }
    [ "$(cat "$root/$STAMP_NAME")" = "$(expected_stamp)" ] || { log "stamp of $root differs from this script's (package list or format changed)"; return 1; }
    [ -x "$root/usr/bin/blender" ] || { log "no blender in $root"; return 1; }
    in_root "$root" -- blender --version >/dev/null 2>&1 || { log "blender --version fails in $root"; return 1; }
}

ensure_debootstrap() {
    command -v debootstrap >/dev/null && return
    log "installing debootstrap on the host"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends debootstrap >/dev/null
}

build() {
    local new="$ROOT.new" mirror t0=$SECONDS
    mirror=$(host_mirror)
    remove_tree "$new"
    mkdir -p "$(dirname "$ROOT")"
    ensure_debootstrap
    log "debootstrap --variant=$VARIANT $SUITE $new $mirror"
    # In a private mount namespace too: debootstrap mounts /proc and /sys in
    # the target, and an interrupted run must not leave them behind.
    in_child unshare --mount --pid --fork --kill-child=SIGKILL --propagation private -- \
        debootstrap --variant="$VARIANT" "$SUITE" "$new" "$mirror" >"$ROOT.debootstrap.log" 2>&1 ||
        { tail -n 30 "$ROOT.debootstrap.log" >&2; die "debootstrap failed (log: $ROOT.debootstrap.log)"; }
    # No daemon may start inside the root while packages install.
    printf '#!/bin/sh\nexit 101\n' >"$new/usr/sbin/policy-rc.d"
    chmod 755 "$new/usr/sbin/policy-rc.d"
    # minbase has no /etc/mtab; Blender's file browser reads it.
    ln -sfn ../proc/self/mounts "$new/etc/mtab"
    printf 'APT::Install-Recommends "false";\nAPT::Install-Suggests "false";\n' >"$new/etc/apt/apt.conf.d/90trapeze"
    log "apt-get install ${PACKAGES[*]}"
    in_root "$new" --network -- sh -c 'apt-get update -qq && apt-get install -y -qq --no-install-recommends "$@" && apt-get clean' \
        sh "${PACKAGES[@]}" >"$ROOT.apt.log" 2>&1 ||
        { tail -n 30 "$ROOT.apt.log" >&2; die "apt-get install failed (log: $ROOT.apt.log)"; }
    in_root "$new" -- blender --version >/dev/null 2>&1 || die "blender --version fails in the new root"
    expected_stamp >"$new/$STAMP_NAME"
    remove_tree "$ROOT"
    mv "$new" "$ROOT"
    log "built $ROOT in $((SECONDS - t0)) s ($(du -sh --one-file-system "$ROOT" | cut -f1))"
}

# One lock per root: `ensure` and `destroy` take it exclusively, `run` shared,
# so a rebuild never pulls a root from under a running Blender.
lock() {
    mkdir -p "$(dirname "$ROOT")"
    exec 9>"$ROOT.lock"
    flock "$1" 9
}

cmd=${1:-}; shift || true
case "$cmd" in
    __inner) inner "$@";;
    ensure)
        # Check under a shared lock (other runs may go on); rebuild under an
        # exclusive one, checking again once it is held.
        lock -s
        if [ ! -e "$ROOT.new" ] && [ -z "$(mounts_under "$ROOT")" ] && healthy "$ROOT"; then
            log "root $ROOT is healthy"; exit 0
        fi
        flock -u 9; lock -x; clean_mounts
        if [ -e "$ROOT.new" ]; then log "removing half-built $ROOT.new"; remove_tree "$ROOT.new"; fi
        if healthy "$ROOT"; then log "root $ROOT is healthy"; else build; fi;;
    check) lock -s; healthy "$ROOT";;
    run)
        lock -s
        [ -z "$(mounts_under "$ROOT")" ] || { flock -u 9; lock -x; clean_mounts; flock -u 9; lock -s; }
        [ -f "$ROOT/$STAMP_NAME" ] || die "no root at $ROOT: run '$0 ensure' first"
        in_root "$ROOT" "$@";;
    clean-mounts) lock -x; clean_mounts;;
    path) echo "$ROOT";;
    destroy) lock -x; clean_mounts; remove_tree "$ROOT.new"; remove_tree "$ROOT"; log "removed $ROOT";;
    *) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2;;
esac
