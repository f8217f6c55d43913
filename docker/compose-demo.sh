#!/usr/bin/env bash
# make compose-demo: the docker compose stack (profile sim) flies the paper's mission, verified by the
# gateway's own status. On a fresh machine of this kind it installs what is missing (docker.io,
# Debian's docker-compose, debootstrap), starts dockerd if none runs (and stops it after), makes a
# base image with debootstrap from the host's own Debian mirror (no registry is reachable), builds a
# wheelhouse on the host (containers have no package index), builds the image, runs the stack, waits
# for the landing, brings it down. Exit 0 only if the mission completed.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
BASE_IMAGE=${BASE_IMAGE:-mhg-base:bookworm}
IMAGE=mpc-hil-gateway:dev
COMPOSE=(docker-compose -p mhg -f docker/compose.yaml --profile sim)
TIMEOUT_S=${TIMEOUT_S:-300}
STARTED_DOCKERD=""

log() { printf 'compose-demo: %s\n' "$*"; }

cleanup() {
    if [ -n "${COMPOSE_UP:-}" ]; then
        "${COMPOSE[@]}" logs --no-color --tail 40 gateway > runs/compose-demo/gateway.log 2>&1 || true
        "${COMPOSE[@]}" down -v --timeout 30 > /dev/null 2>&1 || true
    fi
    if [ -n "$STARTED_DOCKERD" ]; then
        log "stopping the dockerd this script started (pid $STARTED_DOCKERD)"
        kill "$STARTED_DOCKERD" 2> /dev/null || true
        wait "$STARTED_DOCKERD" 2> /dev/null || true
    fi
}
trap cleanup EXIT
mkdir -p runs/compose-demo

missing=()
command -v dockerd > /dev/null || missing+=(docker.io)
command -v docker-compose > /dev/null || missing+=(docker-compose)
command -v debootstrap > /dev/null || missing+=(debootstrap)
if [ ${#missing[@]} -gt 0 ]; then
    log "installing ${missing[*]}"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" > /dev/null
fi

if ! docker info > /dev/null 2>&1; then
    log "starting dockerd (no bridge, no iptables: host networking only)"
    dockerd --bridge=none --iptables=false --ip6tables=false > runs/compose-demo/dockerd.log 2>&1 &
    STARTED_DOCKERD=$!
    for _ in $(seq 60); do docker info > /dev/null 2>&1 && break; sleep 1; done
    docker info > /dev/null 2>&1 || { log "dockerd did not start: runs/compose-demo/dockerd.log"; exit 1; }
fi

if ! docker image inspect "$BASE_IMAGE" > /dev/null 2>&1; then
    # The host's own Debian mirror, as its apt configuration names it.
    mirror=$(awk '/^URIs:/ {print $2; exit}' /etc/apt/sources.list.d/debian.sources 2> /dev/null || true)
    [ -n "$mirror" ] || mirror=$(awk '/^deb / {print $2; exit}' /etc/apt/sources.list)
    rootfs=$(mktemp -d)
    log "making $BASE_IMAGE with debootstrap (bookworm, python3 + venv)"
    debootstrap --variant=minbase --include=python3,python3-venv,ca-certificates bookworm "$rootfs" "$mirror" \
        > runs/compose-demo/debootstrap.log 2>&1
    tar -C "$rootfs" -c . | docker import - "$BASE_IMAGE" > /dev/null
    rm -rf "$rootfs"
fi

log "building the wheelhouse (the project and its runtime dependencies)"
rm -rf docker/wheelhouse
"$PY" -m pip wheel --quiet --disable-pip-version-check -w docker/wheelhouse '.[mocap]'
log "building $IMAGE on $BASE_IMAGE"
docker build --quiet --network host --build-arg "BASE_IMAGE=$BASE_IMAGE" -t "$IMAGE" -f docker/Dockerfile . > /dev/null

log "up: router, vehicle-sim, mocap-sim, gateway (host network)"
COMPOSE_UP=1
# The lab profile's secrets need `make certs`; compose warns about them even for the sim profile.
up=$("${COMPOSE[@]}" up -d --quiet-pull 2>&1) || { printf '%s\n' "$up"; exit 1; }
printf '%s\n' "$up" | grep -v 'undefined secret file' || true
deadline=$((SECONDS + TIMEOUT_S))
state=""
last=""
while [ $SECONDS -lt $deadline ]; do
    status=$("$PY" -m gateway.cli status --json --timeout 3 2> /dev/null || true)
    state=$(printf '%s' "$status" | "$PY" -c 'import json,sys; d=sys.stdin.read(); print(json.loads(d)["state"] if d else "")')
    phase=$(printf '%s' "$status" | "$PY" -c 'import json,sys; d=sys.stdin.read(); print((json.loads(d).get("tick") or {}).get("phase", "") if d else "")')
    if [ "$state/$phase" != "$last" ]; then log "gateway: ${state:-no status yet}${phase:+ / $phase}"; last="$state/$phase"; fi
    [ "$state" = landed ] && [ "$phase" = touchdown ] && break
    [ "$state" = stopped ] && break
    sleep 1
done
health=$(docker inspect --format '{{.State.Health.Status}}' mhg_gateway_1 2> /dev/null || echo unknown)
log "gateway container health: $health"
if [ "$state" = landed ]; then
    log "mission completed: the gateway reports LANDED after touchdown"
    exit 0
fi
log "mission FAILED (last state '${state}'); the gateway's log: runs/compose-demo/gateway.log"
exit 1
