#!/usr/bin/env bash
# Sets up .venv (if needed) and runs the default test suite (everything but `slow`), spread
# over the machine's cores (pytest-xdist; `-n 0` runs it in one process).
# Usage: bash scripts/test.sh [extra pytest args]
set -euo pipefail
cd "$(dirname "$0")/.."
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c 'import graspjax, pytest, hypothesis, xdist' 2>/dev/null; then
  python3 -m venv .venv
  .venv/bin/pip install -q --upgrade pip
  .venv/bin/pip install -q -e ".[dev]"
fi
exec .venv/bin/python -m pytest -m "not slow" --timeout=900 -n auto --dist worksteal "$@"
