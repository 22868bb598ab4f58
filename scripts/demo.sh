#!/usr/bin/env bash
# Installs rili (see install.sh) and runs the short demo: `rili demo` on built-in defaults.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install.sh
. .venv/bin/activate
rili demo "$@"
