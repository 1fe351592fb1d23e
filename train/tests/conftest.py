import sys
from pathlib import Path

TRAIN = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(TRAIN))
sys.path.insert(0, str(Path(__file__).resolve().parent))
