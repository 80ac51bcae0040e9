#!/bin/sh
# The image's entrypoint: `flexmlfd ARGS` as the unprivileged user flexmlfd (uid 10001).
#
# Compose mounts a service's secrets as the host's own files (bind mounts: mode 600, owned by whoever
# ran `flexmlfd credentials`; Compose ignores a secret's uid/gid/mode without Swarm), which that user
# cannot read. So the container starts as root for this script only: it copies the service's secrets
# into /run/flexmlfd (the user's, mode 700, files 400), points ZENOH_CONFIG and every argument naming
# /run/secrets/... at the copies, makes sure the runs volume is the user's, and then execs flexmlfd as
# that user with no capabilities left (setpriv, from util-linux), so PID 1 is the role itself.
# Started as any other user (`docker run --user`, or a secrets folder that user can read) it execs at once.
set -eu
APP=10001
if [ "$(id -u)" = 0 ]; then
    if [ -d /run/secrets ]; then
        install -d -m 700 -o "$APP" -g "$APP" /run/flexmlfd
        for f in /run/secrets/*; do
            if [ -f "$f" ]; then install -m 400 -o "$APP" -g "$APP" "$f" /run/flexmlfd/; fi
        done
        case ${ZENOH_CONFIG:-} in /run/secrets/*) export ZENOH_CONFIG="/run/flexmlfd/${ZENOH_CONFIG#/run/secrets/}" ;; esac
        for a do
            shift
            case $a in /run/secrets/*) a="/run/flexmlfd/${a#/run/secrets/}" ;; esac
            set -- "$@" "$a"
        done
    fi
    # a volume made before the image had this user (or a bind mount of root's folder)
    if [ -d /runs ] && [ "$(stat -c %u /runs)" != "$APP" ]; then chown -R "$APP:$APP" /runs; fi
    exec setpriv --reuid="$APP" --regid="$APP" --clear-groups --inh-caps=-all --bounding-set=-all \
        --no-new-privs -- flexmlfd "$@"
fi
exec flexmlfd "$@"
