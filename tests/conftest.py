import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="session")
def sim_config():
    from sim.config import load_sim_config

    return load_sim_config()


@pytest.fixture
def rng():
    return np.random.default_rng(0)
