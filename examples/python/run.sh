#!/usr/bin/env bash
# Runs examples/python/campaign.py against a real coordinator and worker (the binary that `cargo test`
# built), with a token, and checks that it succeeds. Used by .ci/run; bounded in time; cleans up.
set -euo pipefail
cd "$(dirname "$0")/../.."
bin=target/debug/evoadapt
work=$(mktemp -d)
pids=()
cleanup() { kill "${pids[@]}" 2>/dev/null || true; wait 2>/dev/null || true; rm -rf "$work"; }
trap cleanup EXIT
echo "python-example-token" > "$work/token"
"$bin" coordinator --db "$work/py.db" --listen 127.0.0.1:0 --token-file "$work/token" 2> "$work/coordinator.log" &
pids+=($!)
for _ in $(seq 1 100); do
  addr=$(sed -n 's/^coordinator listening on //p' "$work/coordinator.log" | head -1)
  [ -n "$addr" ] && break
  sleep 0.1
done
[ -n "${addr:-}" ] || { echo "the coordinator did not start"; cat "$work/coordinator.log"; exit 1; }
"$bin" worker --coordinator "http://$addr" --threads 2 --token-file "$work/token" 2> "$work/worker.log" &
pids+=($!)
timeout 180 python3 examples/python/campaign.py "$addr" --token "$(cat "$work/token")"
