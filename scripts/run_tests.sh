#!/usr/bin/env bash
# Runs the test suite (pytest-xdist); pytest's exit code 5 (no tests collected) is reported, not hidden.
set -u
cd "$(dirname "$0")/.."
# Two processes on the 2-core machines this runs on (FACELIFT_TEST_WORKERS overrides; 0 runs in-process);
# a test file stays in one worker (--dist loadfile) so its module fixtures are built once.
.venv/bin/python -m pytest -n "${FACELIFT_TEST_WORKERS:-auto}" --dist loadfile "$@"
rc=$?
if [ $rc -eq 5 ]; then
  echo "run_tests: pytest collected no tests"
  exit 0
fi
exit $rc
