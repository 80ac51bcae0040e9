import os
import sys
from pathlib import Path

import pytest

from fleet.config import SHIPPED

ROOT = Path(__file__).resolve().parents[1]
CONFIG = SHIPPED / "beacon_homing.toml"
sys.path.insert(0, str(ROOT))
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture
def cfg():
    from fleet.config import load_config

    return load_config(CONFIG)
