#!/bin/sh
# The real-client check (python/tests cannot hold it: torch + torchvision + stable-worldmodel's
# env extras are ~3 GB): a venv with stable-worldmodel 0.1.1 from PyPI and this checkout's
# hilewm, then scripts/swm_client.py (its WorldModelPolicy and pymunk PushT driving
# hilewm.swm.CEMSolver on the shipped LeWM for a short episode).
# Usage: scripts/swm_client.sh [VENV]   (default .swm-venv; reused when it exists)
# Measured on the 2-core EPYC of BENCHMARKS.md: ~2 min of installs into a venv that already
# had torch, ~10 min to build the wheel from a cold target/, 45 s for the episode itself.
set -eu
cd "$(dirname "$0")/.."
VENV=${1:-.swm-venv}
if [ ! -x "$VENV/bin/python" ]; then
    python3 -m venv "$VENV"
fi
# The top-level `import stable_worldmodel` needs imageio beyond its declared dependencies;
# PushT needs pymunk, pygame, shapely and OpenCV (its `env` extra, less the other suites).
"$VENV/bin/python" -m pip install -q "stable-worldmodel==0.1.1" pymunk pygame shapely opencv-python-headless imageio ./python
"$VENV/bin/python" scripts/swm_client.py
