#!/usr/bin/env bash
# Create (or reuse) .venv-interop: the readers that check ardemo's exports with their own code.
#   robomimic 0.3.0 (+ six, missing from its dependencies), lerobot-dataset 0.4.4 (imports as
#   `ledataset`), lerobot-doctor 0.2.0, rosbags and mcap(-ros1-support), on torch==2.13.0 (the CPU
#   wheel on disk) with the torchvision 0.28.0 wheel, which is a CUDA build: see
#   scripts/interop/torchvision_cpu_shim.py and docs/export.md for how it is made importable.
# These are test-only readers: nothing of them goes into ardemo's runtime (.venv).
# Cached: nothing is installed when this script and the shim are unchanged since the last success.
# Usage: bash scripts/install_interop.sh
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
VENV=.venv-interop
PY="${PYTHON:-python3}"
STAMP="$VENV/.ardemo-interop-installed"
HASH="$(cat scripts/install_interop.sh scripts/interop/torchvision_cpu_shim.py | sha256sum | cut -d' ' -f1)"
if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$HASH" ]; then
  exit 0
fi
if [ ! -x "$VENV/bin/python" ]; then
  echo ">> creating $VENV (export readers: robomimic, ledataset, lerobot-doctor)"
  "$PY" -m venv "$VENV"
fi
echo ">> installing the export readers into $VENV (first time: a few minutes)"
"$VENV/bin/python" -m pip install -q --upgrade pip 2>&1 | grep -v "^WARNING: Location" || true
# torch is pinned and installed in the same command as everything that depends on it, so that pip
# takes the CPU wheel on disk instead of resolving a multi-GB CUDA build.
"$VENV/bin/python" -m pip install -q \
  "torch==2.13.0" "torchvision==0.28.0" \
  "robomimic==0.3.0" "six" \
  "lerobot-dataset==0.4.4" "lerobot-doctor==0.2.0" \
  "rosbags>=0.11,<0.12" "mcap>=1.2,<2" "mcap-ros1-support>=0.7,<1" "h5py" "pyarrow" \
  2>&1 | grep -v "^WARNING: Location" || true
SITE="$("$VENV/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
cp scripts/interop/torchvision_cpu_shim.py "$SITE/_ardemo_torchvision_shim.py"
echo "import _ardemo_torchvision_shim" > "$SITE/_ardemo_torchvision_shim.pth"
"$VENV/bin/python" - <<'PY' || { echo "error: the export readers in .venv-interop do not import" >&2; exit 1; }
import torch, torchvision, robomimic, lerobot_doctor, rosbags, mcap_ros1  # noqa: F401
from robomimic.utils.dataset import SequenceDataset  # noqa: F401
from ledataset.datasets.lerobot_dataset import LeRobotDataset  # noqa: F401
assert torch.__version__.startswith("2.13.0"), torch.__version__
print(f"   torch {torch.__version__}, torchvision {torchvision.__version__}, robomimic {robomimic.__version__}")
PY
echo "$HASH" > "$STAMP"
