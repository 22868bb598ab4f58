#!/usr/bin/env bash
# Installs rili and everything it needs into ./.venv (idempotent; a second run is quick).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
. .venv/bin/activate
python -m pip install -q --upgrade pip
# The CPU build of torch first: a bare `torch` requirement would pull a CUDA build of several GB.
python -m pip install -q "torch==2.13.0"
python -m pip install -q -e ".[app,parallel,test]"
