#!/usr/bin/env bash
# One entry point for a fresh machine: `bash scripts/dev.sh run` sets up and runs the main job
# (a dry run against the stub vehicle, on defaults that land); `bash scripts/dev.sh test` sets
# up and runs lint + the whole test suite. Both create .venv and install the project on first use.
set -euo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
VENV=.venv

setup_python() {
  if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
  fi
  # Reinstall only when pyproject.toml changed since the last install.
  stamp="$VENV/.aaal-installed"
  if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    "$VENV/bin/python" -m pip install --quiet -e '.[test]'
    touch "$stamp"
  fi
}

setup_system() {
  # The ground-link tests start their own mosquitto broker on 127.0.0.1.
  if ! command -v mosquitto >/dev/null 2>&1 && [ ! -x /usr/sbin/mosquitto ]; then
    sudo_cmd=""
    [ "$(id -u)" -ne 0 ] && sudo_cmd="sudo"
    $sudo_cmd apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $sudo_cmd apt-get install -y -qq mosquitto mosquitto-clients >/dev/null
  fi
}

cmd=${1:-run}
shift || true
case "$cmd" in
  run)
    setup_python
    exec "$VENV/bin/aaal" dry-run "$@"
    ;;
  test)
    setup_system
    setup_python
    "$VENV/bin/ruff" check .
    # pytest exits 5 when it collected no test: that is a failure here, like any other non-zero.
    exec "$VENV/bin/python" -m pytest "$@"
    ;;
  *)
    echo "usage: bash scripts/dev.sh run|test [args...]" >&2
    exit 2
    ;;
esac
