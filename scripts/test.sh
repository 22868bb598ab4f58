#!/usr/bin/env bash
# Installs rili (see install.sh) and the app's test browser (install_browser.sh), then runs
# the whole test suite, slow tests included.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
bash scripts/install_browser.sh  # chromium and playwright-core for the app's browser test
. .venv/bin/activate
python -m pytest -q "$@"
