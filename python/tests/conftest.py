"""Shared fixtures: the committed parity fixtures (tests/fixtures/, made by
train/make_fixtures.py) and the `hilewm` binary the CLI comparisons run."""
import os
import pathlib
import shutil

import pytest

import hilewm

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"
# Every fixture but the decoder probe, which is not a world model.
MODEL_FIXTURES = ["tiny", "tiny-lewm", "tiny-v5-f16", "tiny-cnn", "tiny-bf16"]


def fixture(name, file):
    return FIXTURES / name / f"{file}.safetensors"


@pytest.fixture(scope="session")
def tiny():
    """The tiny Hi-LeWM fixture model (28x28 frames, D 32, A 10, d_l 8), one thread."""
    return hilewm.load(fixture("tiny", "model"), threads=1)


@pytest.fixture(scope="session")
def cli():
    """The `hilewm` binary: $HILEWM_BIN, else the workspace's build (cargo build makes it)."""
    for p in (os.environ.get("HILEWM_BIN"), ROOT / "target" / "release" / "hilewm", ROOT / "target" / "debug" / "hilewm",
              shutil.which("hilewm")):
        if p and pathlib.Path(p).is_file():
            return str(p)
    pytest.fail("no hilewm binary: run `cargo build` at the repository root or set HILEWM_BIN")
