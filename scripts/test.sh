#!/usr/bin/env bash
# The tests: the fast suite always; the slow learning checks too when SAMARL_SLOW=1.
# The slow ones (11 learning checks) take about 11 min with two processes on 2 cores; CI runs them.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
# The replay's browser test needs Debian's Chromium; install it when we may, else it is skipped.
if ! command -v chromium >/dev/null 2>&1 && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
  (apt-get update -qq && apt-get install -y -qq chromium >/dev/null) || echo "chromium not installed: browser tests will be skipped"
fi
. .venv/bin/activate
# Lint and format (ruff, configured in pyproject.toml): a finding stops the run before the tests.
ruff check src tests benchmarks scripts
ruff format --check --quiet src tests benchmarks scripts || { echo "ruff format: run 'ruff format src tests benchmarks scripts'"; exit 1; }
python -m pytest -q -n 2 "$@"
if [ "${SAMARL_SLOW:-0}" = "1" ]; then
  python -m pytest -q -m slow -n 2 -p no:cacheprovider || { rc=$?; [ $rc -eq 5 ] || exit $rc; }
fi
