"""At the tiny size, the module tree equals upstream stable-worldmodel + transformers.ViTModel
(skipped where those are not installed; the published-size run is recorded in train/README.md)."""
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "compare_upstream.py"


@pytest.mark.skipif(importlib.util.find_spec("stable_worldmodel") is None
                    or importlib.util.find_spec("transformers") is None,
                    reason="stable-worldmodel / transformers not installed")
def test_tiny_matches_upstream():
    r = subprocess.run([sys.executable, str(SCRIPT), "--preset", "tiny"], capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    rep = json.loads(r.stdout)
    assert rep["key_sets_equal"]
    assert rep["max_rel_err_ours_vs_upstream"] <= 1e-6
