#!/usr/bin/env bash
# CI gate: starts a jointlab server on a free loopback port, submits SPEC with its thresholds,
# waits, writes OUT/junit.xml, OUT/figures.txt, the job's plots (OUT/plots/*.png) and badge,
# stops the server, and exits with `jointlab submit`'s status: 0 passed, 1 a threshold missed,
# 2 usage/transport error or spec refused, 3 the job failed.
#
#   examples/ci/gate.sh [SPEC.json] [OUT]        (JOINTLAB=path/to/jointlab, default build/jointlab)
set -uo pipefail
spec="${1:-examples/ci/gate.json}"
out="${2:-ci-out}"
bin="${JOINTLAB:-build/jointlab}"
mkdir -p "$out/plots"
work="$(mktemp -d)"
trap 'kill "$server" 2>/dev/null; wait "$server" 2>/dev/null; rm -rf "$work"' EXIT

"$bin" serve --db "$work/ci.db" --listen 127.0.0.1:0 --port-file "$work/port" --workers 2 \
  > "$out/serve.log" 2>&1 &
server=$!
for _ in $(seq 300); do [ -s "$work/port" ] && break; sleep 0.1; done
if [ ! -s "$work/port" ]; then
  echo "gate: the server did not start; see $out/serve.log" >&2
  exit 2
fi
url="http://127.0.0.1:$(cat "$work/port")"

"$bin" submit --server "$url" "$spec" --wait --junit "$out/junit.xml" | tee "$out/figures.txt"
status=${PIPESTATUS[0]}

# The plots and the badge of the job, for the pipeline's artifacts.
job="$(sed -n 's|^result: .*/api/v1/jobs/||p' "$out/figures.txt")"
for plot in $(sed -n 's|^  plots: ||p' "$out/figures.txt"); do
  curl -sf -o "$out/plots/$(basename "$plot")" "$plot" || echo "gate: cannot fetch $plot" >&2
done
if [ -n "$job" ]; then
  metric="$(sed -n 's|^  threshold \([a-z0-9_]*\) .*|\1|p' "$out/figures.txt" | head -n1)"
  curl -sf -o "$out/badge.svg" "$url/api/v1/jobs/$job/badge.svg${metric:+?metric=$metric}" || true
fi
exit "$status"
