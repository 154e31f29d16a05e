#!/usr/bin/env bash
# Install everything the tests need, then lint, type-check and run the whole test suite.
# Extra arguments go to pytest (e.g. -k nod, -m "not browser").
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --test
PY=${PYTHON:-python3}
"$PY" -m ruff check .
"$PY" -m mypy  # the type checker, configured in pyproject.toml ([tool.mypy])
"$PY" -m pytest -p no:cacheprovider "$@"
