#!/usr/bin/env bash
# Start, stop or query a local Label Studio server for the instruction review round trip.
#
#   scripts/labelstudio-server.sh start [--data-dir DIR] [--port P] [--root DIR] [--timeout S]
#   scripts/labelstudio-server.sh status [--data-dir DIR]
#   scripts/labelstudio-server.sh stop   [--data-dir DIR]
#
# start: runs the server on 127.0.0.1 with its database under DIR (a fresh temporary directory when
# none is given), creates the admin user and a legacy API token at first start, enables local-files
# serving under the document root (default DIR/files; frames pushed for review are written there),
# waits until GET /health answers UP, writes the server PID to DIR/labelstudio.pid and prints the
# lines to source, e.g.  eval "$(scripts/labelstudio-server.sh start)"
#   export LCVN_BENCH_LS_URL=http://127.0.0.1:P
#   export LCVN_BENCH_LS_TOKEN=...
#   export LCVN_BENCH_LS_ROOT=DIR/files
#   export LCVN_BENCH_LS_DATA=DIR
# The same lines are kept in DIR/labelstudio.env (mode 600). A restart with the same DIR reuses the
# database, the admin and the token stored there.
# stop: kills the process whose PID start wrote (and its process group, which start created for it),
# never a process found by name.
#
# Environment: LCVN_BENCH_LS_VENV (server venv; default from scripts/bootstrap.sh --label-studio),
# LCVN_BENCH_LS_DATA, LCVN_BENCH_LS_PORT, LCVN_BENCH_LS_ROOT, LCVN_BENCH_LS_ADMIN (email),
# LCVN_BENCH_LS_PASSWORD, LCVN_BENCH_LS_START_TIMEOUT (seconds, default 240).
set -euo pipefail

CACHE=${LCVN_BENCH_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/lcvn-bench}
VENV=${LCVN_BENCH_LS_VENV:-$CACHE/label-studio-1.23.2}
DATA=${LCVN_BENCH_LS_DATA:-}
PORT=${LCVN_BENCH_LS_PORT:-}
ROOT=${LCVN_BENCH_LS_ROOT:-}
TIMEOUT=${LCVN_BENCH_LS_START_TIMEOUT:-240}

die() { echo "labelstudio-server: error: $*" >&2; exit 1; }
say() { echo "labelstudio-server: $*" >&2; }

cmd=${1:-}
[ -n "$cmd" ] || die "usage: $0 start|stop|status [--data-dir DIR] [--port P] [--root DIR] [--timeout S]"
shift
while [ $# -gt 0 ]; do
  case "$1" in
    --data-dir) DATA=$2; shift 2 ;;
    --port) PORT=$2; shift 2 ;;
    --root) ROOT=$2; shift 2 ;;
    --timeout) TIMEOUT=$2; shift 2 ;;
    *) die "unknown option '$1' (options: --data-dir DIR --port P --root DIR --timeout S)" ;;
  esac
done

healthy() {  # $1 = url
  curl -fsS --max-time 3 "$1/health" 2>/dev/null | grep -q '"UP"'
}

pid_alive() {  # $1 = pid
  [ -n "$1" ] && kill -0 "$1" 2>/dev/null
}

case "$cmd" in
start)
  [ -x "$VENV/bin/label-studio" ] || die "no Label Studio server at $VENV (run: scripts/bootstrap.sh --label-studio, or set LCVN_BENCH_LS_VENV)"
  if [ -z "$DATA" ]; then
    DATA=$(mktemp -d "${TMPDIR:-/tmp}/lcvn-ls.XXXXXX")
  fi
  mkdir -p "$DATA"
  DATA=$(cd "$DATA" && pwd)
  PIDFILE="$DATA/labelstudio.pid"
  ENVFILE="$DATA/labelstudio.env"
  if [ -f "$PIDFILE" ] && pid_alive "$(cat "$PIDFILE")"; then
    die "a server started from $DATA is already running (PID $(cat "$PIDFILE")); stop it first: $0 stop --data-dir $DATA"
  fi
  # Credentials are created once per data directory and reused on restart (the database keeps them).
  SECRETS="$DATA/.admin"
  if [ ! -f "$SECRETS" ]; then
    umask 077
    {
      echo "ADMIN=${LCVN_BENCH_LS_ADMIN:-admin@lcvn-bench.local}"
      echo "PASSWORD=${LCVN_BENCH_LS_PASSWORD:-$(python3 -c 'import secrets; print(secrets.token_urlsafe(18))')}"
      # Label Studio stores legacy tokens in a 40-character key column.
      echo "TOKEN=$(python3 -c 'import secrets; print(secrets.token_hex(20))')"
    } >"$SECRETS"
    umask 022
  fi
  ADMIN=$(sed -n 's/^ADMIN=//p' "$SECRETS")
  PASSWORD=$(sed -n 's/^PASSWORD=//p' "$SECRETS")
  TOKEN=$(sed -n 's/^TOKEN=//p' "$SECRETS")
  if [ -z "$PORT" ]; then
    PORT=$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
  fi
  ROOT=${ROOT:-$DATA/files}
  mkdir -p "$ROOT"
  ROOT=$(cd "$ROOT" && pwd)
  URL="http://127.0.0.1:$PORT"
  LOG="$DATA/labelstudio.log"
  say "starting Label Studio on $URL (data $DATA, log $LOG; a fresh database takes 60-95 s)"
  # sentry-sdk 3 rejects an option the server passes unless the DSNs are empty; the legacy-token flag
  # must be set when the organisation is created (first start) or legacy tokens get 401. The admin
  # credentials go through the environment only, so they never show in the process list.
  env SENTRY_DSN="" FRONTEND_SENTRY_DSN="" LATEST_VERSION_CHECK=false COLLECT_ANALYTICS=false \
    LABEL_STUDIO_BASE_DATA_DIR="$DATA" \
    LABEL_STUDIO_USERNAME="$ADMIN" LABEL_STUDIO_PASSWORD="$PASSWORD" LABEL_STUDIO_USER_TOKEN="$TOKEN" \
    LABEL_STUDIO_ENABLE_LEGACY_API_TOKEN=true \
    LABEL_STUDIO_DISABLE_SIGNUP_WITHOUT_LINK=true \
    LABEL_STUDIO_LOCAL_FILES_SERVING_ENABLED=true \
    LABEL_STUDIO_LOCAL_FILES_DOCUMENT_ROOT="$ROOT" \
    setsid "$VENV/bin/label-studio" start --no-browser --internal-host 127.0.0.1 --port "$PORT" \
      --data-dir "$DATA" --enable-legacy-api-token >"$LOG" 2>&1 </dev/null &
  PID=$!
  echo "$PID" >"$PIDFILE"
  waited=0
  until healthy "$URL"; do
    if ! pid_alive "$PID"; then
      rm -f "$PIDFILE"
      die "the server exited during start; last lines of $LOG: $(tail -n 5 "$LOG" | tr '\n' ' ')"
    fi
    if [ "$waited" -ge "$TIMEOUT" ]; then
      kill -TERM -- "-$PID" 2>/dev/null || kill -TERM "$PID" 2>/dev/null || true
      rm -f "$PIDFILE"
      die "no 'UP' from $URL/health after ${TIMEOUT}s (see $LOG; raise --timeout on a slow machine)"
    fi
    sleep 2
    waited=$((waited + 2))
  done
  umask 077
  {
    echo "export LCVN_BENCH_LS_URL=$URL"
    echo "export LCVN_BENCH_LS_TOKEN=$TOKEN"
    echo "export LCVN_BENCH_LS_ROOT=$ROOT"
    echo "export LCVN_BENCH_LS_DATA=$DATA"
  } >"$ENVFILE"
  umask 022
  say "up after ${waited}s, PID $PID (admin $ADMIN; password in $SECRETS)"
  cat "$ENVFILE"
  ;;
stop)
  [ -n "$DATA" ] || die "which server? pass --data-dir DIR (or set LCVN_BENCH_LS_DATA)"
  PIDFILE="$DATA/labelstudio.pid"
  [ -f "$PIDFILE" ] || { say "no PID file at $PIDFILE: nothing to stop"; exit 0; }
  PID=$(cat "$PIDFILE")
  if pid_alive "$PID"; then
    # start ran the server as the leader of its own process group: end that group, by this PID only.
    kill -TERM -- "-$PID" 2>/dev/null || kill -TERM "$PID" 2>/dev/null || true
    for _ in $(seq 1 30); do
      pid_alive "$PID" || break
      sleep 0.5
    done
    if pid_alive "$PID"; then
      kill -KILL -- "-$PID" 2>/dev/null || kill -KILL "$PID" 2>/dev/null || true
    fi
    say "stopped PID $PID"
  else
    say "PID $PID is not running"
  fi
  rm -f "$PIDFILE"
  ;;
status)
  [ -n "$DATA" ] || die "which server? pass --data-dir DIR (or set LCVN_BENCH_LS_DATA)"
  PIDFILE="$DATA/labelstudio.pid"
  ENVFILE="$DATA/labelstudio.env"
  if [ -f "$PIDFILE" ] && pid_alive "$(cat "$PIDFILE")"; then
    URL=$(sed -n 's/^export LCVN_BENCH_LS_URL=//p' "$ENVFILE" 2>/dev/null || true)
    if [ -n "$URL" ] && healthy "$URL"; then
      say "running: PID $(cat "$PIDFILE"), $URL/health is UP"
      exit 0
    fi
    say "PID $(cat "$PIDFILE") is running but not (yet) healthy"
    exit 1
  fi
  say "not running (data dir $DATA)"
  exit 3
  ;;
*)
  die "unknown command '$cmd' (use start, stop or status)"
  ;;
esac
