#!/usr/bin/env bash
# A throw-away PostgreSQL cluster for the tests (Debian's postgresql-15, never a mock):
#   tests/support/pg_cluster.sh start DIR [durable]
#                                           initdb into a new /tmp/jointlab-pg.XXXXXX, start it
#                                           on a free loopback port, write its URL to DIR/url;
#                                           fsync off unless `durable` (PostgreSQL's defaults:
#                                           fsync and synchronous_commit on, for throughput
#                                           figures a production database would give)
#   tests/support/pg_cluster.sh stop DIR    stop it and remove both
#   tests/support/pg_cluster.sh restart DIR fast|immediate
#                                           restart it on its port (what an upgrade or a
#                                           failover does to the clients)
#   tests/support/pg_cluster.sh down DIR    stop it (-m fast), keeping its data
#   tests/support/pg_cluster.sh up DIR      start it again on its port
# Run as root (a CI container), the cluster belongs to the postgres user (PostgreSQL refuses
# to run as root); local connections are trusted (loopback only, a temporary cluster).
set -euo pipefail
cmd=${1:-}
dir=${2:-}
durable=${3:-}
fsync=off
if [ "$durable" = durable ]; then fsync=on; fi
[ -n "$cmd" ] && [ -n "$dir" ] || { echo "usage: $0 start|stop|restart|down|up DIR" >&2; exit 2; }
bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1)
[ -x "$bin/initdb" ] || { echo "pg_cluster: no PostgreSQL server (apt install postgresql-15)" >&2; exit 1; }
as_owner() {
  if [ "$(id -u)" -eq 0 ]; then runuser -u postgres -- "$@"; else "$@"; fi
}
case $cmd in
  start)
    if [ -f "$dir/url" ] && [ -f "$dir/datadir" ] &&
      as_owner "$bin/pg_ctl" -D "$(cat "$dir/datadir")" status >/dev/null 2>&1; then
      exit 0  # already running
    fi
    bash "$0" stop "$dir"
    mkdir -p "$dir"
    # The cluster lives in /tmp: the owner (postgres, when run as root) may not be able to
    # reach a build tree under /root.
    data=$(mktemp -d /tmp/jointlab-pg.XXXXXX)
    echo "$data" >"$dir/datadir"
    if [ "$(id -u)" -eq 0 ]; then chown postgres "$data"; fi
    user=$(if [ "$(id -u)" -eq 0 ]; then echo postgres; else id -un; fi)
    as_owner "$bin/initdb" -D "$data/data" --auth=trust --username="$user" --encoding=UTF8 \
      --locale=C.UTF-8 >"$dir/initdb.log" 2>&1 || { cat "$dir/initdb.log" >&2; exit 1; }
    port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    as_owner "$bin/pg_ctl" -D "$data/data" -l "$data/server.log" -w -t 60 \
      -o "-c listen_addresses=127.0.0.1 -c port=$port -c unix_socket_directories=$data -c max_connections=200 -c fsync=$fsync -c shared_buffers=64MB" \
      start >/dev/null || { cat "$data/server.log" >&2; exit 1; }
    echo "postgresql://$user@127.0.0.1:$port/postgres" >"$dir/url"
    ;;
  restart)
    mode=${3:-fast}
    data=$(cat "$dir/datadir")
    as_owner "$bin/pg_ctl" -D "$data/data" -l "$data/server.log" -w -t 60 -m "$mode" restart \
      >/dev/null || { cat "$data/server.log" >&2; exit 1; }
    ;;
  down)
    data=$(cat "$dir/datadir")
    as_owner "$bin/pg_ctl" -D "$data/data" -w -t 60 -m fast stop >/dev/null
    ;;
  up)
    # postmaster.opts keeps the options of the last start (the port among them).
    data=$(cat "$dir/datadir")
    opts=$(sed -e 's/^[^ ]* //' "$data/data/postmaster.opts")
    eval "set -- $opts"
    as_owner "$bin/pg_ctl" -D "$data/data" -l "$data/server.log" -w -t 60 -o "$*" start \
      >/dev/null || { cat "$data/server.log" >&2; exit 1; }
    ;;
  stop)
    if [ -f "$dir/datadir" ]; then
      data=$(cat "$dir/datadir")
      if [ -d "$data/data" ]; then
        as_owner "$bin/pg_ctl" -D "$data/data" -m immediate stop >/dev/null 2>&1 || true
      fi
      case $data in /tmp/jointlab-pg.*) rm -rf "$data" ;; esac
    fi
    rm -rf "$dir"
    ;;
  *) echo "usage: $0 start|stop|restart|down|up DIR" >&2; exit 2 ;;
esac
