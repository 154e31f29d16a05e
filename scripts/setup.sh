#!/usr/bin/env bash
# Install cbpa-console and everything its tests need, idempotently.
#   scripts/setup.sh          the package and its runtime dependencies
#   scripts/setup.sh --test   plus the test tools and Debian's chromium (browser tests)
set -euo pipefail
cd "$(dirname "$0")/.."

want_test=0
[ "${1:-}" = "--test" ] && want_test=1

PY=${PYTHON:-python3}
if [ "$want_test" = 1 ]; then
  "$PY" -m pip install --quiet --disable-pip-version-check -e '.[test]'
  if ! command -v chromium >/dev/null 2>&1; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
      echo "setup: installing Debian's chromium for the browser tests" >&2
      apt-get update -qq >/dev/null
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
      echo "setup: chromium not found and cannot apt-get it; browser tests will be skipped" >&2
    fi
  fi
else
  "$PY" -m pip install --quiet --disable-pip-version-check -e .
fi
# Build the compiled kernels now (cached beside the modules), not during a first run.
"$PY" -c "from console.runtime import warm_up; warm_up()"
