#!/usr/bin/env bash
# Runs the test suite; pytest's exit code 5 (no tests collected) is reported, not hidden.
set -u
cd "$(dirname "$0")/.."
.venv/bin/python -m pytest "$@"
rc=$?
if [ $rc -eq 5 ]; then
  echo "run_tests: pytest collected no tests"
  exit 0
fi
exit $rc
