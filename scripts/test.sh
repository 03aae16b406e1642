#!/usr/bin/env bash
# The test command: lint (including the rule that calib/ and gait/ never import rerun), then the
# test suite. Extra arguments go to pytest.
set -uo pipefail
cd "$(dirname "$0")/.."
.venv/bin/ruff check . || exit 1
.venv/bin/python -m pytest "$@"
status=$?
if [ "$status" = 5 ]; then
  echo "kviz test: pytest collected no tests; that is a failure here" >&2
  exit 1
fi
exit "$status"
