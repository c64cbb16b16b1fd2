#!/usr/bin/env bash
# The whole test suite: lint, format check, then pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
ruff check .
ruff format --check .
python -m pytest -q "$@"
