#!/usr/bin/env bash
# Installs rili (see install.sh) and the app's test browser (install_browser.sh), then runs
# the whole test suite, slow tests included, on every core (pytest-xdist; the tests that share one
# fixture's work or files are grouped onto one worker by their xdist_group marks).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
bash scripts/install_browser.sh  # chromium and playwright-core for the app's browser test
. .venv/bin/activate
python -m pytest -q -n auto --dist loadgroup "$@"
