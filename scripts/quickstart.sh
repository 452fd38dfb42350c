#!/usr/bin/env bash
# Run ardemo's main job on the embedded default (synthetic AR demonstrator -> ... -> results).
# Usage: bash scripts/quickstart.sh [--out DIR] [--n N]
source "$(dirname "$0")/_venv.sh" "learn"
exec .venv/bin/ardemo quickstart "$@"
