#!/usr/bin/env bash
# The main job: builds jointlab, starts the server on the default database (./jointlab.db) on a
# free loopback port, submits the paper experiment (examples/paper.json) with curl, waits for it,
# prints its figures and the URL of its result, and stops the server (SIGTERM) unless --keep.
# Exit status: that of `jointlab show` (0 succeeded, 1 a threshold missed, 3 the job failed).
# JOINTLAB_PORT=8080 picks a fixed port instead of a free one.
set -euo pipefail
cd "$(dirname "$0")/.."

keep=0
for a in "$@"; do
  case "$a" in
    --keep) keep=1 ;;
    -h|--help) sed -n '2,7p' "$0"; exit 0 ;;
    *) echo "usage: scripts/main.sh [--keep]" >&2; exit 2 ;;
  esac
done

./scripts/build.sh

log=build/serve.log
port_file=build/serve.port
rm -f "$port_file"
./build/jointlab serve --db ./jointlab.db --listen "127.0.0.1:${JOINTLAB_PORT:-0}" \
  --port-file "$port_file" >>"$log" 2>&1 &
server=$!
stop_server() {
  if [ "$keep" = 0 ] && kill -0 "$server" 2>/dev/null; then
    kill -TERM "$server"
    wait "$server" || true
  fi
}
trap stop_server EXIT

for _ in $(seq 1 600); do
  [ -s "$port_file" ] && break
  if ! kill -0 "$server" 2>/dev/null; then
    echo "main: the server did not start; its log ($log):" >&2
    tail -n 20 "$log" >&2
    exit 3
  fi
  sleep 0.1
done
url="http://127.0.0.1:$(cat "$port_file")"
until curl -fsS "$url/healthz" >/dev/null 2>&1; do sleep 0.1; done
echo "main: server $url (database ./jointlab.db, log $log)"

headers=$(curl -fsS -D - -o /dev/null -H 'Content-Type: application/json' \
  --data-binary @examples/paper.json "$url/api/v1/jobs")
id=$(printf '%s\n' "$headers" | tr -d '\r' | sed -n 's|^[Ll]ocation: /api/v1/jobs/||p')
if [ -z "$id" ]; then
  echo "main: the server did not queue examples/paper.json" >&2
  exit 3
fi
echo "main: submitted examples/paper.json as job $id; waiting for it"
echo

status=0
./build/jointlab show --server "$url" --wait "$id" || status=$?

if [ "$keep" = 1 ]; then
  echo
  echo "main: the server keeps running at $url (pid $server); stop it with: kill $server"
fi
exit "$status"
