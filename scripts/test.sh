#!/usr/bin/env bash
# Run ardemo's test suite (all of it, the slow and browser tests too). Extra args go to pytest.
# Each issue's optional extras and system installs have their own line below (keep them apart).
EXTRAS="dev"

# extras for the real Fetch (issue 9):

# extras for learning (issue 10):
EXTRAS="$EXTRAS,learn"

# extras for generation / fan-out (issue 11):
EXTRAS="$EXTRAS,ray"

# extras for review / viewer (issue 12):
EXTRAS="$EXTRAS,view"

source "$(dirname "$0")/_venv.sh" "$EXTRAS"

bash scripts/install_browser.sh

# system installs for the real Fetch (issue 9):
bash scripts/install_ros.sh   # Debian ros_comm (rospy, actionlib, rosmaster, messages) + .pth into .venv

# separate venvs for export readers (issue 10):
bash scripts/install_interop.sh || echo "warning: .venv-interop (export readers) could not be made; tests/test_export_interop.py will fail" >&2

# installs for generation / fan-out (issue 11):

# installs for review / viewer (issue 12):

exec .venv/bin/python -m pytest -q "$@"
