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


# nav.timeout_s 6: a trip is 30 control steps; the 3-step model rarely reaches anything, which
# is fine where this site is used: the schedule, the records, the reports and recordings
MISSION_CONFIG = (
    "place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.2}\n"
    "train: {batch: 32, eval_pairs: 100}\nnav: {timeout_s: 6.0, max_collisions: 1000}\n"
)


@pytest.fixture(scope="session")
def mission_site(tmp_path_factory):
    """A small urban site with a model, a graph and two goals (gate, shed)."""
    from agent.cli import main
    from tests.helpers import collect, write_config

    root = tmp_path_factory.mktemp("missions")
    cfg = write_config(root, MISSION_CONFIG)
    s = str(root / "site")
    collect(s, "urban", 0.6, cfg)
    assert main(["train", "--site", s, "--steps", "3", "--config", cfg, "--quiet"]) == 0
    assert main(["graph", "build", "--site", s, "--config", cfg]) == 0
    for name, node in (("gate", 3), ("shed", 40)):
        assert main(["goals", "add", "--site", s, name, "--node", str(node), "--config", cfg]) == 0
    return root, s, cfg
