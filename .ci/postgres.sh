#!/usr/bin/env bash
# Start a throw-away PostgreSQL server on 127.0.0.1 for the sweep tests (tests/test_sweep_postgres.py).
# Installs Debian's postgresql when no server binaries are present. Prints the URL to use:
#   export GRASPZOO_TEST_POSTGRES=$(.ci/postgres.sh)
# Stop it with: .ci/postgres.sh stop
set -euo pipefail
PORT=${GRASPZOO_PG_PORT:-55432}
DATA=${GRASPZOO_PG_DATA:-/tmp/graspzoo-pg}
DB=graspzoo_test

pgbin() { ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1; }
as_pg() { if [ "$(id -u)" = 0 ]; then su postgres -s /bin/sh -c "$*"; else sh -c "$*"; fi; }

if [ "${1:-start}" = stop ]; then
    as_pg "$(pgbin)/pg_ctl -D $DATA -m fast stop" >&2 || true
    exit 0
fi
if [ -z "$(pgbin)" ]; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq postgresql; } >&2
fi
BIN=$(pgbin)
if [ ! -f "$DATA/PG_VERSION" ]; then
    mkdir -p "$DATA"
    [ "$(id -u)" = 0 ] && chown postgres "$DATA"
    as_pg "$BIN/initdb -D $DATA -A trust -U postgres" >/dev/null
fi
if ! as_pg "$BIN/pg_ctl -D $DATA status" >/dev/null 2>&1; then
    as_pg "$BIN/pg_ctl -D $DATA -l $DATA/server.log -w -o \"-c listen_addresses=127.0.0.1 -p $PORT -k /tmp\" start" >&2
fi
as_pg "$BIN/psql -h 127.0.0.1 -p $PORT -U postgres -tAc \"SELECT 1 FROM pg_database WHERE datname='$DB'\"" | grep -q 1 \
    || as_pg "$BIN/createdb -h 127.0.0.1 -p $PORT -U postgres $DB" >&2
echo "postgresql://postgres@127.0.0.1:$PORT/$DB"
