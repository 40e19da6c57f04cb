"""The shipped source model (models/pretrained/urban) on an urban town it never saw.

Thresholds (README): on a fresh urban seed, pairwise ordering accuracy >= ORDERING and
negative recall >= NEGATIVE_RECALL; chance is 0.5 for ordering.
"""

import numpy as np
import pytest

from configs.schema import load_config
from learner.data import load_episodes
from learner.metrics import offline_metrics
from models import checkpoint as ckpt_io
from tests.helpers import collect, write_config

ORDERING = 0.70
NEGATIVE_RECALL = 0.70
SMALL = "collect: {episode_minutes: 1.5}\n"


@pytest.fixture(scope="module")
def fresh_town(tmp_path_factory):
    root = tmp_path_factory.mktemp("fresh")
    # seed 321: the source model was trained on urban seeds 0-3
    collect(root / "site", "urban", 4.5, write_config(root, SMALL), seed=321)
    return root / "site"


def test_pretrained_model_loads_with_the_cpu_profile():
    config = load_config()
    ck = ckpt_io.load(ckpt_io.pretrained_dir() / "urban", expect=config.model)
    assert ck.config.encoder == "compact" and ck.config.fusion == "late"
    assert ck.card["steps"] >= 1000 and ck.card["data"]["train_frames"] > 10_000
    assert (ckpt_io.pretrained_dir() / "urban" / "model.safetensors").stat().st_size < 20e6


def test_pretrained_model_generalises_to_a_fresh_town(fresh_town):
    from learner.session import open_store

    config = load_config()
    ck = ckpt_io.load(ckpt_io.pretrained_dir() / "urban", expect=config.model)
    data = load_episodes(open_store(fresh_town, config), (config.model.width, config.model.height))
    assert len(data) == 3
    m = offline_metrics(ck.model, data, np.random.default_rng(0), 1500)
    assert m["ordering_acc"] >= ORDERING, m
    assert m["negative_recall"] >= NEGATIVE_RECALL, m
