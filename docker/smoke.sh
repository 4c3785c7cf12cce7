#!/usr/bin/env bash
# The compose stack, really run, on a machine with no access to an image registry:
#
#   bash docker/smoke.sh            (as root; .ci/run runs it)
#
# 1. Installs Debian's docker.io, docker-compose and debootstrap when missing, and starts a private
#    dockerd (its own socket, data root and bridge in 198.19.0.0/16, a range reserved for testing
#    network devices), so that no Docker already on the machine is touched.
# 2. Builds the image offline: a Debian bookworm base made with debootstrap (cached between runs), the
#    release binary built on the host, and the final stage of docker/Dockerfile applied to them — its RUN
#    line runs in the root file system, its USER, WORKDIR, VOLUME, EXPOSE, ENTRYPOINT and CMD become the
#    image's configuration — so the image is the one the Dockerfile describes, without pulling its bases.
# 3. `docker-compose up --scale worker=3` with docker/compose.yaml as users run it; submits a campaign
#    through the published port; takes the stack `down` in the middle of the campaign and `up` again; and
#    checks that the database survived on its volume, the coordinator resumed, and every run, history
#    and genome (with its lineage) equals an embedded run of the same campaign.
#
# Everything it starts or makes is stopped and removed on exit, also when it fails; only the
# debootstrap base stays, cached.
set -euo pipefail
cd "$(dirname "$0")/.."
repo=$PWD

say() { echo "smoke: $*" >&2; }
fail() { say "FAILED: $*"; exit 1; }

[ "$(id -u)" = 0 ] || fail "needs root (it starts dockerd and runs debootstrap)"
missing=()
command -v dockerd >/dev/null || missing+=(docker.io)
command -v docker-compose >/dev/null || missing+=(docker-compose)
command -v debootstrap >/dev/null || missing+=(debootstrap)
if [ ${#missing[@]} -gt 0 ]; then
    say "installing ${missing[*]}"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}" >/dev/null
fi
# The docker client of the docker.io package, which matches its daemon (another one may come first on PATH).
docker=/usr/bin/docker
[ -x "$docker" ] || docker=$(command -v docker)

work=$(mktemp -d /tmp/evoadapt-smoke.XXXXXX)
state=/run/evoadapt-smoke
export DOCKER_HOST=unix://$state/docker.sock
compose=(docker-compose --project-name evoadapt-smoke --file docker/compose.yaml)
dockerd_pid=
stack=
cleanup() {
    set +e
    [ -n "$stack" ] && "${compose[@]}" down --volumes --timeout 10 >/dev/null 2>&1
    if [ -n "$dockerd_pid" ]; then
        kill "$dockerd_pid" 2>/dev/null
        wait "$dockerd_pid" 2>/dev/null
        rm -rf /var/lib/evoadapt-smoke-docker
    fi
    rm -rf "$work" "$state"
}
trap cleanup EXIT

# 1. A private dockerd — unless one already runs here: two daemons would fight over the same bridge and
# iptables chains, so then the stack runs on that one (as project evoadapt-smoke, removed at the end).
mkdir -p "$state"
if pgrep -x dockerd >/dev/null; then
    export DOCKER_HOST=unix:///var/run/docker.sock
    say "a dockerd already runs on this machine; using it (its bridge, not 198.19.0.0/16; evoadapt:latest is replaced)"
else
    dockerd --host "$DOCKER_HOST" --data-root /var/lib/evoadapt-smoke-docker --exec-root "$state/exec" \
        --pidfile "$state/dockerd.pid" --bip 198.19.0.1/24 \
        --default-address-pool base=198.19.16.0/20,size=24 >"$work/dockerd.log" 2>&1 &
    dockerd_pid=$!
    for _ in $(seq 100); do
        "$docker" version >/dev/null 2>&1 && break
        kill -0 "$dockerd_pid" 2>/dev/null || { tail -20 "$work/dockerd.log" >&2; fail "dockerd did not start"; }
        sleep 0.3
    done
fi
"$docker" version >/dev/null 2>&1 || fail "dockerd did not answer within 30 s"
say "dockerd $("$docker" version --format '{{.Server.Version}}') on $DOCKER_HOST"

# 2. The image, offline.
cache=${XDG_CACHE_HOME:-$HOME/.cache}/evoadapt-smoke
base=$cache/bookworm-minbase.tar
if [ ! -s "$base" ]; then
    mirror=$(cat /etc/apt/sources.list /etc/apt/sources.list.d/* 2>/dev/null | grep -oE "https?://[^ ]+/debian/?$|https?://[^ ]+/debian/? " | head -1 | tr -d " " || true)
    say "debootstrap bookworm from ${mirror:=http://deb.debian.org/debian} (once; cached in $cache)"
    mkdir -p "$cache"
    debootstrap --variant=minbase bookworm "$work/base" "$mirror" >"$work/debootstrap.log" 2>&1 ||
        { tail -20 "$work/debootstrap.log" >&2; fail "debootstrap"; }
    tar -C "$work/base" -cf "$base.partial" . && mv "$base.partial" "$base"
    rm -rf "$work/base"
fi
say "building the release binary"
cargo build --release --locked --quiet --bin evoadapt
evoadapt=$repo/target/release/evoadapt

rootfs=$work/rootfs
mkdir -p "$rootfs"
tar -C "$rootfs" -xf "$base"
final_stage=$(awk '/^FROM /{stage=""} {stage=stage $0 "\n"} END{printf "%s", stage}' docker/Dockerfile)
grep -q 'COPY --from=build /src/target/release/evoadapt /usr/local/bin/evoadapt' <<<"$final_stage" ||
    fail "docker/Dockerfile's final stage no longer copies the binary to /usr/local/bin/evoadapt; update this script"
install -m 0755 "$evoadapt" "$rootfs/usr/local/bin/evoadapt"
while read -r run; do
    chroot "$rootfs" /bin/sh -c "$run" || fail "the Dockerfile's RUN line failed in the base: $run"
done < <(sed -n 's/^RUN //p' <<<"$final_stage")
changes=()
while read -r line; do
    changes+=(--change "$line")
done < <(grep -E '^(USER|WORKDIR|VOLUME|EXPOSE|ENTRYPOINT|CMD) ' <<<"$final_stage")
tar -C "$rootfs" -c . | "$docker" import "${changes[@]}" - evoadapt:latest >/dev/null
say "image evoadapt:latest imported ($("$docker" image inspect evoadapt:latest --format '{{.Config.User}} {{json .Config.Entrypoint}} {{json .Config.Cmd}}'))"

# 3. The stack.
cat >"$work/campaign.toml" <<'EOF'
name = "compose smoke test"
seeds = [1, 2]
path_seeds = [11, 12]
scenarios_per_genome = 2
[ga]
population = 16
generations = 30
EOF
url=http://127.0.0.1:50051
cli() { "$evoadapt" "$@"; }
up() {
    "${compose[@]}" up --detach --no-build --scale worker=3 >"$work/compose-up.log" 2>&1 ||
        { cat "$work/compose-up.log" >&2; fail "docker-compose up"; }
    for _ in $(seq 120); do
        cli runs --coordinator "$url" >/dev/null 2>&1 && return 0
        sleep 0.5
    done
    "${compose[@]}" logs --tail 30 >&2
    fail "the coordinator did not answer on $url within 60 s"
}
stack=1
generations_done() { cli runs --coordinator "$url" --json | python3 -c 'import json,sys; print(sum(r["generations_done"] for r in json.load(sys.stdin)))'; }

up
workers=$("${compose[@]}" ps --quiet worker | wc -l)
[ "$workers" = 3 ] || fail "expected 3 worker containers, found $workers"
campaign=$(cli submit --coordinator "$url" --config "$work/campaign.toml" --json |
    python3 -c 'import json,sys; print(json.load(sys.stdin)["campaign_id"])')
say "campaign $campaign submitted to 3 workers; taking the stack down in the middle"
for _ in $(seq 600); do
    done_before=$(generations_done)
    [ "$done_before" -ge 20 ] && break
    sleep 0.2
done
[ "$done_before" -ge 20 ] || fail "the campaign made no progress in 120 s"
"${compose[@]}" down --timeout 30 >/dev/null 2>&1 || fail "docker-compose down"
"$docker" volume inspect evoadapt-smoke_evoadapt-data >/dev/null || fail "the database volume did not survive down"

up
done_after=$(generations_done)
[ "$done_after" -ge "$done_before" ] || fail "after up, $done_after generations done; before down, $done_before"
[ "$done_after" -lt 120 ] || fail "the campaign finished before the stack went down; make it longer"
say "up again: the database kept $done_after of 120 generations (at least $done_before); resuming"
cli watch "$campaign" --coordinator "$url" >/dev/null 2>&1 || fail "watch"
"${compose[@]}" logs --no-color coordinator >"$work/coordinator.log" 2>&1
grep -q "resumed unfinished runs" "$work/coordinator.log" ||
    { tail -20 "$work/coordinator.log" >&2; fail "the coordinator's log does not say it resumed"; }

# The results equal an embedded run's: runs and histories asked of the live coordinator, genomes with
# their lineage links read from the database file on the volume once the stack is down.
cli evolve --db "$work/embedded.db" --config "$work/campaign.toml" >/dev/null 2>&1 || fail "the embedded run"
same() {
    cmp -s "$work/compose.out" "$work/embedded.out" ||
        { diff "$work/compose.out" "$work/embedded.out" | head -10 >&2; fail "$1 differs from the embedded run"; }
}
compare_live() {
    local what=$1
    shift
    cli "$@" --coordinator "$url" >"$work/compose.out" || fail "$* from the coordinator"
    cli "$@" --db "$work/embedded.db" >"$work/embedded.out" || fail "$* from the embedded run"
    same "$what"
}
compare_live "the runs" runs --json
runs=$(cli runs --db "$work/embedded.db" --json | python3 -c 'import json,sys; print(" ".join(str(r["run_id"]) for r in json.load(sys.stdin)))')
for run in $runs; do
    compare_live "run $run's history" history "$run" --json
done
"${compose[@]}" down --timeout 30 >/dev/null 2>&1 || fail "docker-compose down"
volume=$("$docker" volume inspect evoadapt-smoke_evoadapt-data --format '{{.Mountpoint}}')
for run in $runs; do
    cli export genomes "$run" --format csv --db "$volume/evoadapt.db" >"$work/compose.out" || fail "genomes of run $run on the volume"
    cli export genomes "$run" --format csv --db "$work/embedded.db" >"$work/embedded.out" || fail "genomes of run $run"
    same "run $run's genomes and lineage"
done
say "passed: $(wc -w <<<"$runs") runs through down and up equal the embedded run, bit for bit"
