#!/usr/bin/env bash
# Installs what the app's end-to-end browser test needs (tests/test_app.py): Debian's chromium,
# node with npm, and playwright-core in tests/e2e/node_modules (never a browser download of its
# own). Idempotent, and quick when everything is there. The apt part needs root, as in CI;
# anyone else is told what to install, and the browser test skips while chromium is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
missing=()
[ -x /usr/bin/chromium ] || missing+=(chromium)
command -v node >/dev/null 2>&1 || missing+=(nodejs)
command -v npm >/dev/null 2>&1 || missing+=(npm)
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${missing[@]}" >/dev/null
  else
    echo "install_browser.sh: not root, so not installing ${missing[*]} (sudo apt-get install ${missing[*]})" >&2
    exit 0
  fi
fi
if [ ! -d tests/e2e/node_modules/playwright-core ]; then
  (cd tests/e2e && npm ci --no-audit --no-fund --silent)
fi
