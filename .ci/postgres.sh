# Source me: a throw-away PostgreSQL server for the tests, from the distribution's
# packages, listening on the loopback interface only, in a temporary folder;
# stopped and removed when the sourcing shell exits. Exports
#   FAMILIES_TEST_POSTGRES   its maintenance database (tests make their own databases)
#   FAMILIES_PG_SERVER       the server URL without a database
pg_bin=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -1 || true)
if [ -z "$pg_bin" ]; then
    echo "ci: installing PostgreSQL from the distribution's packages" >&2
    as_root=""
    [ "$(id -u)" -ne 0 ] && as_root="sudo"
    $as_root apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $as_root apt-get install -y -qq --no-install-recommends postgresql >/dev/null
    pg_bin=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -1)
fi
pg_dir=$(mktemp -d /tmp/families-ci-pg.XXXXXX)
pg_run=()
if [ "$(id -u)" -eq 0 ]; then          # the server refuses to run as root
    chown postgres "$pg_dir"
    pg_run=(runuser -u postgres --)
fi
pg_port=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
"${pg_run[@]}" "$pg_bin/initdb" -D "$pg_dir/data" -A trust -U postgres --no-sync >"$pg_dir/initdb.log" 2>&1 \
    || { cat "$pg_dir/initdb.log" >&2; exit 1; }
"${pg_run[@]}" "$pg_bin/pg_ctl" -D "$pg_dir/data" -l "$pg_dir/server.log" -w \
    -o "-h 127.0.0.1 -p $pg_port -k $pg_dir -F" start >/dev/null \
    || { cat "$pg_dir/server.log" >&2; exit 1; }
_families_pg_stop() {
    "${pg_run[@]}" "$pg_bin/pg_ctl" -D "$pg_dir/data" -m fast -w stop >/dev/null 2>&1 || true
    rm -rf "$pg_dir"
}
trap _families_pg_stop EXIT
export FAMILIES_PG_SERVER="postgresql+psycopg://postgres@127.0.0.1:$pg_port"
export FAMILIES_TEST_POSTGRES="$FAMILIES_PG_SERVER/postgres"
echo "ci: PostgreSQL $("$pg_bin/postgres" --version | awk '{print $3}') on 127.0.0.1:$pg_port ($pg_dir)" >&2
