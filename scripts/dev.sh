#!/usr/bin/env bash
# One entry point for a fresh machine. It builds what is missing, then runs:
#   scripts/dev.sh demo  [args]   the main job: `ros2 run bee_sim world` (a full distributed episode)
#   scripts/dev.sh test  [args]   the test suite (pytest args, e.g. -m "not ros" for the fast tier)
#   scripts/dev.sh lint           ruff on everything, mypy (strict) on the config and the core
#   scripts/dev.sh bench [name]   the benchmarks (JSON on stdout)
#   scripts/dev.sh shell          a shell with the workspace sourced
# What it builds, each step only when needed: .venv with the pinned packages of requirements.txt
# (ROS 2 Jazzy from PyPI wheels among them), then the colcon workspace (build/, install/).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
VENV=${BEE_SIM_VENV:-$ROOT/.venv}
PY=$(command -v python3.11 || command -v python3)

ensure_env() {
  local stamp
  stamp="$VENV/.bee_sim-$(cat requirements.txt scripts/fix_ros_wheels.sh | sha256sum | cut -c1-16)"
  [ -f "$stamp" ] && return 0
  echo "== setting up $VENV (once): pinned packages from requirements.txt" >&2
  [ -x "$VENV/bin/python" ] || "$PY" -m venv "$VENV"
  "$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements.txt 2>&1 \
    | grep -v "is ignored: it is neither a file nor a directory" >&2 || true
  "$VENV/bin/python" -c "import rclpy, numpy, pettingzoo, mcap_ros2" \
    || { echo "dev.sh: the package install failed (see above)" >&2; exit 1; }
  scripts/fix_ros_wheels.sh "$VENV"
  rm -f "$VENV"/.bee_sim-*
  touch "$stamp"
}

ensure_build() {
  export PATH="$VENV/bin:$PATH" AMENT_PREFIX_PATH="$VENV"
  if ! colcon build --symlink-install --base-paths . msg_schemas \
        --event-handlers console_cohesion- summary- status- terminal_title- \
        > build.log 2>&1; then
    tail -40 build.log >&2
    echo "dev.sh: colcon build failed; the full log is in build.log" >&2
    exit 1
  fi
  set +u
  # shellcheck disable=SC1091
  source install/setup.bash
  set -u
}

cmd=${1:-}
[ $# -gt 0 ] && shift
case "$cmd" in
  demo)
    ensure_env; ensure_build
    mkdir -p out
    exec ros2 run bee_sim world --record out/run --render out/episode.gif "$@" ;;
  test)
    ensure_env; ensure_build
    exec python -m pytest -q tests "$@" ;;
  lint)
    ensure_env
    "$VENV/bin/ruff" check .
    exec "$VENV/bin/mypy" ;;
  bench)
    ensure_env; ensure_build
    if [ $# -gt 0 ]; then exec python "bench/$1.py" "${@:2}"; fi
    for b in bench/*.py; do python "$b"; done ;;
  shell)
    ensure_env; ensure_build
    exec bash -i ;;
  *)
    sed -n '2,9p' "$0" >&2
    exit 2 ;;
esac
