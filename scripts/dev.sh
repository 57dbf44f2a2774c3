#!/usr/bin/env bash
# One entry point for a fresh machine: it builds .venv (pinned packages) when needed, then
#   scripts/dev.sh demo  [args]   run the main job: a greedy episode, score printed, GIF written
#   scripts/dev.sh test  [args]   run the test suite
#   scripts/dev.sh bench [name]   run the benchmarks (JSON on stdout)
#   scripts/dev.sh env            only build the environment
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=${BEE_SIM_VENV:-$ROOT/.venv}
PY=$(command -v python3.11 || command -v python3)

ensure_env() {
  local stamp
  stamp="$VENV/.bee_sim-$(cat requirements.txt setup.py | sha256sum | cut -c1-16)"
  [ -f "$stamp" ] && return 0
  echo "== setting up $VENV (once; pinned packages from requirements.txt)" >&2
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check --no-deps -e .
  rm -f "$VENV"/.bee_sim-*
  touch "$stamp"
}

cmd=${1:-}
[ $# -gt 0 ] && shift
case "$cmd" in
  env)
    ensure_env ;;
  demo)
    ensure_env
    mkdir -p out
    exec "$VENV/bin/bee-sim" episode --policy greedy --seed 7 --render out/episode.gif "$@" ;;
  test)
    ensure_env
    exec "$VENV/bin/python" -m pytest -q tests "$@" ;;
  bench)
    ensure_env
    if [ $# -gt 0 ]; then
      exec "$VENV/bin/python" "bench/$1.py" "${@:2}"
    fi
    for b in bench/*.py; do "$VENV/bin/python" "$b"; done ;;
  *)
    sed -n '2,7p' "$0" >&2
    exit 2 ;;
esac
