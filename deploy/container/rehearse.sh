#!/usr/bin/env bash
# Rehearses the image's runtime stage without a container runtime: runs
# motiond and motionctl from BIN_DIR (default target/release) as uid/gid
# 10001 with no capabilities and no_new_privs, an empty environment and
# deploy/container/motiond.toml, in a private mount namespace where / and
# /tmp are read-only and only a fresh data directory is writable (as
# readOnlyRootFilesystem and the volume in deploy/k8s). It checks the
# health verb (the HEALTHCHECK), that calls need a token, the admin token
# bootstrap on the live database, an online backup, and a clean SIGTERM.
# Needs root (unshare, mount, setpriv) and ports 50051 and 9464 free on
# this machine; talks to 127.0.0.1 only.
#   bash deploy/container/rehearse.sh [BIN_DIR]
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
bin=$(cd "${1:-$here/../../target/release}" && pwd)
[ "$(id -u)" = 0 ] || { echo "rehearse.sh: needs root (unshare, setpriv)" >&2; exit 2; }
for b in motiond motionctl; do
  [ -x "$bin/$b" ] || { echo "rehearse.sh: no $bin/$b (cargo build --release -p motion-server -p motion-cli)" >&2; exit 2; }
done

work=$(mktemp -d /tmp/motion-rehearse.XXXXXX)
trap 'rm -rf "$work"' EXIT
chmod 0755 "$work"
install -d -m 0755 "$work/bin" "$work/etc"
install -m 0755 "$bin/motiond" "$bin/motionctl" "$work/bin/"
install -m 0644 "$here/motiond.toml" "$work/etc/motiond.toml"
install -d -o 10001 -g 10001 -m 0700 "$work/data"

cat > "$work/inside.sh" <<'EOF'
set -euo pipefail
work=$1
# Only the data directory stays writable.
mount --bind "$work/data" "$work/data"
mount -o remount,bind,ro /
mount -o remount,bind,ro /tmp 2>/dev/null || true
if touch /.rehearse-probe 2>/dev/null; then echo "FAIL: / is writable"; exit 1; fi
as_motion() { setpriv --reuid 10001 --regid 10001 --clear-groups --no-new-privs --bounding-set=-all env -i "$@"; }
if as_motion MOTION_SERVER=http://127.0.0.1:50051 "$work/bin/motionctl" health >/dev/null 2>&1; then
  echo "FAIL: something already serves on 127.0.0.1:50051"; exit 1
fi
# The image's ENTRYPOINT and CMD; the database moved into the test's
# data directory (an environment variable wins over the file).
# (setpriv and env exec: $! is motiond itself.)
setpriv --reuid 10001 --regid 10001 --clear-groups --no-new-privs --bounding-set=-all \
  env -i MOTION_DATABASE="$work/data/motiond.db" "$work/bin/motiond" --config "$work/etc/motiond.toml" \
  > "$work/data/motiond.log" 2>&1 &
pid=$!
# Never leave the daemon behind when a check fails.
trap 'kill -TERM "$pid" 2>/dev/null || true' EXIT
ok=
for _ in $(seq 1 60); do
  if as_motion MOTION_SERVER=http://127.0.0.1:50051 "$work/bin/motionctl" health; then ok=1; break; fi
  sleep 1
done
[ -n "$ok" ] || { echo "FAIL: never healthy"; cat "$work/data/motiond.log"; exit 1; }
if as_motion MOTION_SERVER=http://127.0.0.1:50051 "$work/bin/motionctl" robot list 2>/dev/null; then
  echo "FAIL: a call without a token was answered"; exit 1
fi
token=$(as_motion "$work/bin/motiond" token create --database "$work/data/motiond.db" --role admin --name root | tail -1)
as_motion MOTION_SERVER=http://127.0.0.1:50051 MOTION_TOKEN="$token" "$work/bin/motionctl" robot list
as_motion MOTION_SERVER=http://127.0.0.1:50051 MOTION_TOKEN="$token" "$work/bin/motionctl" admin backup "$work/data/copy.db"
kill -TERM "$pid"
wait "$pid"
trap - EXIT
echo "rehearse.sh: OK (motiond exited 0 after SIGTERM)"
EOF
unshare --mount --propagation private bash "$work/inside.sh" "$work"
