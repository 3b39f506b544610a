#!/usr/bin/env bash
# Builds deploy/Containerfile with podman on a machine that reaches
# Debian's archive but no container registry, and runs the result:
#   1. debootstrap a minimal trixie and import it under the runtime
#      stage's base name (docker.io/library/debian:trixie-slim);
#   2. STAND-IN for the build stage's base (docker.io/library/rust:...):
#      that Debian plus binaries built on the host, and a `cargo` that
#      copies them into target/ — so the build stage's instructions run,
#      but not a compile inside the image;
#   3. `podman build --format docker` of the real Containerfile (its
#      runtime stage for real: apt, the user, the layout, the metadata);
#   4. the image's metadata, then the image's binaries as its user in a
#      build step (this kind of machine's OCI runtime cannot start
#      containers, so `podman run` and the HEALTHCHECK timer are not
#      exercised): health, a refused call, the admin bootstrap, SIGTERM.
# Needs root, podman, debootstrap; ports 50051/9464 free (127.0.0.1 only).
#   bash deploy/container/podman-rehearse.sh [BIN_DIR]   (default target/debug)
set -euo pipefail

repo=$(cd "$(dirname "$0")/../.." && pwd)
bin=$(cd "${1:-$repo/target/debug}" && pwd)
work=$(mktemp -d /tmp/motion-podman.XXXXXX)
trap 'rm -rf "$work"' EXIT
iso=(--isolation chroot --pull=never --network host)

# (Removed again at the end, like the stand-in, when made here.)
made_base=
if ! podman image exists docker.io/library/debian:trixie-slim; then
  made_base=docker.io/library/debian:trixie-slim
  debootstrap --variant=minbase trixie "$work/root" http://deb.debian.org/debian > "$work/debootstrap.log"
  rm -rf "$work/root/var/lib/apt/lists/"* "$work/root/var/cache/apt/archives/"*.deb
  tar -C "$work/root" -c . | podman import - docker.io/library/debian:trixie-slim > /dev/null
fi

rust_tag=$(sed -n 's/^ARG RUST_VERSION=//p' "$repo/deploy/Containerfile")
mkdir "$work/standin"
install -m 0755 "$bin/motiond" "$bin/motionctl" "$work/standin/"
cat > "$work/standin/cargo" <<'EOF'
#!/bin/sh
echo "stand-in cargo (no compile): $*" >&2
mkdir -p /src/target/release && cp /prebuilt/motiond /prebuilt/motionctl /src/target/release/
EOF
chmod 0755 "$work/standin/cargo"
cat > "$work/standin/Containerfile" <<'EOF'
FROM docker.io/library/debian:trixie-slim
COPY motiond motionctl /prebuilt/
COPY cargo /usr/local/bin/cargo
EOF
standin="docker.io/library/rust:${rust_tag}-slim-trixie"
# Never leave the stand-in under the real image's name: a later build
# here would take it instead of pulling the real one.
trap 'podman rmi -f "$standin" $made_base > /dev/null 2>&1 || true; rm -rf "$work"' EXIT
podman build -q "${iso[@]}" -t "$standin" "$work/standin" > /dev/null

podman build -q "${iso[@]}" --format docker -f "$repo/deploy/Containerfile" -t motion/motiond:rehearsal "$repo" > /dev/null
podman image inspect motion/motiond:rehearsal --format \
  'user={{.Config.User}} ports={{.Config.ExposedPorts}} volumes={{.Config.Volumes}} entrypoint={{.Config.Entrypoint}} cmd={{.Config.Cmd}} healthcheck={{.Config.Healthcheck}} stop={{.Config.StopSignal}}'

mkdir "$work/check"
cat > "$work/check/Containerfile" <<'EOF'
FROM motion/motiond:rehearsal
RUN set -e; id; ls -ld /var/lib/motion; \
    motiond --config /etc/motion/motiond.toml > /tmp/motiond.log 2>&1 & pid=$!; \
    ok=; for i in $(seq 1 30); do if motionctl health; then ok=1; break; fi; sleep 1; done; \
    [ -n "$ok" ] || { cat /tmp/motiond.log; kill $pid; exit 1; }; \
    if motionctl robot list 2>/dev/null; then echo "FAIL: answered without a token"; kill $pid; exit 1; fi; \
    T=$(motiond token create --database /var/lib/motion/motiond.db --role admin --name root | tail -1); \
    MOTION_TOKEN=$T motionctl robot list; \
    kill -TERM $pid; wait $pid; echo "podman-rehearse.sh: OK (motiond exited 0 after SIGTERM)"
EOF
podman build "${iso[@]}" --no-cache -t motion/motiond:rehearsal-check "$work/check" 2>&1 \
  | grep -E '^(uid=|drwx|http|sim |podman-rehearse|error: Unauth|FAIL)' || true
podman image exists motion/motiond:rehearsal-check
podman rmi -f motion/motiond:rehearsal-check motion/motiond:rehearsal > /dev/null
