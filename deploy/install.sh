#!/usr/bin/env bash
# Install (or remove) the hexapod daemon as a systemd service, from the checkout this script lives in.
#
#   sudo deploy/install.sh               install or upgrade: venv in /opt/hexapod, unit, udev rule, config
#   sudo deploy/install.sh --uninstall   remove all of it but keep /etc/hexapod (your configuration)
#   sudo deploy/install.sh --uninstall --purge   also remove /etc/hexapod
#   deploy/install.sh --root DIR         the same into a staging root (tests, packaging); no systemctl,
#                                        udevadm or useradd calls, no ownership changes. DESTDIR=DIR works too.
#
# Running it again is safe: the venv is reused, the project and unit are upgraded in place, and an existing
# /etc/hexapod/hexapod.toml, REST token or udev rule is never overwritten. Missing tokens are made anew.
# See docs/deploy.md.
set -euo pipefail

usage() {
    sed -n '2,12s/^# \{0,1\}//p' "$0"
}

ROOT="${DESTDIR:-/}"
ACTION=install
PURGE=0
PYTHON="${PYTHON:-python3}"
while [[ $# -gt 0 ]]; do
    case "$1" in
        --root) [[ $# -ge 2 ]] || { echo "install.sh: --root needs a directory" >&2; exit 2; }
                ROOT="$2"; shift 2 ;;
        --root=*) ROOT="${1#--root=}"; shift ;;
        --uninstall) ACTION=uninstall; shift ;;
        --purge) PURGE=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "install.sh: unknown argument '$1' (try --help)" >&2; exit 2 ;;
    esac
done
if [[ "$PURGE" == 1 && "$ACTION" != uninstall ]]; then
    echo "install.sh: --purge only makes sense with --uninstall" >&2
    exit 2
fi

SRC="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
ROOT="$(mkdir -p "$ROOT" && cd "$ROOT" && pwd)"
# Every target path is "$P/..." so a staging root and the real one take the same code path.
if [[ "$ROOT" == / ]]; then P=""; LIVE=1; else P="$ROOT"; LIVE=0; fi

PREFIX=/opt/hexapod
VENV="$PREFIX/venv"
UNIT=/etc/systemd/system/hexapod.service
RULE=/etc/udev/rules.d/99-hexapod.rules
CONFDIR=/etc/hexapod
CONF="$CONFDIR/hexapod.toml"
SERVICE_USER=hexapod

say() { echo "install.sh: $*"; }

# Only for the real root: in a staging root these would act on the machine running the script.
live() {
    if [[ "$LIVE" == 1 ]]; then "$@"; else say "staging root, skipped: $*"; fi
}

need_root() {
    if [[ "$LIVE" == 1 && "$(id -u)" != 0 ]]; then
        echo "install.sh: installing into / needs root (run with sudo, or use --root DIR)" >&2
        exit 1
    fi
}

do_install() {
    need_root
    for f in deploy/hexapod.service deploy/99-hexapod.rules deploy/hexapod.toml pyproject.toml; do
        [[ -f "$SRC/$f" ]] || { echo "install.sh: $SRC/$f is missing; run from a complete checkout" >&2; exit 1; }
    done
    "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || {
        echo "install.sh: $PYTHON is older than Python 3.11 (set PYTHON=/path/to/python3.11)" >&2
        exit 1
    }

    if [[ "$LIVE" == 1 ]] && ! id -u "$SERVICE_USER" >/dev/null 2>&1; then
        say "creating system user $SERVICE_USER"
        useradd --system --no-create-home --home-dir /var/lib/hexapod --shell /usr/sbin/nologin \
            --user-group "$SERVICE_USER"
    fi

    # Reuse an existing venv so an upgrade only reinstalls what changed; recreate it if it is broken
    # (e.g. the system Python it points at was upgraded away).
    if [[ ! -x "$P$VENV/bin/python" ]] || ! "$P$VENV/bin/python" -c 'import sys' 2>/dev/null; then
        say "creating virtualenv $P$VENV"
        rm -rf "$P$VENV"
        mkdir -p "$P$PREFIX"
        "$PYTHON" -m venv "$P$VENV"
    fi
    say "installing the project from $SRC"
    # A regular (non-editable) install, so the service does not depend on this checkout staying put.
    # pip honours PIP_* environment variables (PIP_INDEX_URL, PIP_NO_DEPS, ...) for offline or test runs.
    "$P$VENV/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade "$SRC"

    install -D -m 0644 "$SRC/deploy/hexapod.service" "$P$UNIT"
    # The rule holds this site's USB IDs once edited (docs/deploy.md): like the configuration, never overwrite it.
    if [[ -e "$P$RULE" ]]; then
        cmp -s "$SRC/deploy/99-hexapod.rules" "$P$RULE" \
            || say "keeping existing $P$RULE (the new default is in $SRC/deploy/99-hexapod.rules)"
    else
        install -D -m 0644 "$SRC/deploy/99-hexapod.rules" "$P$RULE"
    fi
    install -d -m 0755 "$P$CONFDIR"
    if [[ -e "$P$CONF" ]]; then
        say "keeping existing $P$CONF (the new default is in $SRC/deploy/hexapod.toml)"
    else
        # 0640 root:hexapod: only the service needs to read it, and an operator may put a token in it.
        install -m 0640 "$SRC/deploy/hexapod.toml" "$P$CONF"
        live chgrp "$SERVICE_USER" "$CONF"
        say "wrote $P$CONF"
    fi
    # The REST tokens the unit's LoadCredential= lines name, one per scope, of this machine's own so that no
    # two installs share one; root-only, as systemd reads them before dropping to the service user. The
    # unit does not start without them, so an upgrade from a configuration with an inline token adds them too.
    local scope token_file
    for scope in command observe; do
        token_file="$P$CONFDIR/$scope.token"
        if [[ -e "$token_file" ]]; then
            continue
        fi
        (umask 077 && "$PYTHON" -c 'import secrets; print(secrets.token_urlsafe(32))' > "$token_file")
        chmod 0600 "$token_file"
        say "wrote $token_file: a new $scope token for the REST API"
    done

    live systemctl daemon-reload
    live udevadm control --reload
    live udevadm trigger --subsystem-match=tty --action=add
    # An upgrade takes effect now if the service runs (its clean stop disables the drives first);
    # a first install leaves starting it to you, after you have read the configuration.
    live systemctl try-restart hexapod.service
    say "installed. Next: edit $CONF, then: systemctl enable --now hexapod"
}

do_uninstall() {
    need_root
    if [[ "$LIVE" == 1 ]] && systemctl list-unit-files hexapod.service >/dev/null 2>&1; then
        # The daemon's clean stop disables the drives; do it before its files disappear under it.
        systemctl disable --now hexapod.service || true
    fi
    rm -f "$P$UNIT" "$P$RULE"
    rm -rf "$P$PREFIX"
    # CacheDirectory=hexapod: numba's machine code for the venv just removed, of no use to anything else.
    rm -rf "$P/var/cache/hexapod"
    if [[ "$PURGE" == 1 ]]; then
        rm -rf "$P$CONFDIR"
        # StateDirectory=hexapod: what the daemon kept between runs.
        rm -rf "$P/var/lib/hexapod"
        if [[ "$LIVE" == 1 ]] && id -u "$SERVICE_USER" >/dev/null 2>&1; then
            userdel "$SERVICE_USER" || true
        fi
    else
        say "kept $P$CONFDIR (use --purge to remove it)"
    fi
    if [[ "$LIVE" == 0 ]]; then
        # In a staging root the parent directories were ours; on a real system they belong to the OS.
        for d in etc/systemd/system etc/systemd etc/udev/rules.d etc/udev opt etc var/lib var/cache var; do
            rmdir "$P/$d" 2>/dev/null || true
        done
    fi
    live systemctl daemon-reload
    live udevadm control --reload
    say "uninstalled"
}

case "$ACTION" in
    install) do_install ;;
    uninstall) do_uninstall ;;
esac
