import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sim.envs  # noqa: F401  (registers the ids)
from sim.config import PLACES
from sim.envs import ENV_IDS


def test_every_place_is_a_registered_environment():
    assert set(ENV_IDS) == set(PLACES)
    assert ENV_IDS["park"] == "ving/Park-v0" and ENV_IDS["tall_grass"] == "ving/TallGrass-v0"
    for env_id in ENV_IDS.values():
        assert env_id in gym.registry


@pytest.mark.filterwarnings("ignore:.*(symmetric and normalized|infinity).*")
def test_env_api_and_no_ground_truth_in_observations():
    env = gym.make("ving/Park-v0", place_seed=3)
    check_env(env.unwrapped, skip_render_check=True)
    obs, info = env.reset(seed=4)
    assert set(obs) == {"image", "odometry"}
    assert obs["image"].shape == (120, 160, 3)
    assert np.all(obs["odometry"] == 0)
    assert set(info) == {"collision", "time", "conditions"}
    obs2, reward, terminated, truncated, info = env.step(np.array([0.5, 0.2], np.float32))
    assert reward == 0.0 and not terminated and not truncated
    assert obs2["odometry"][0] > 0
    gt = env.unwrapped.ground_truth()
    assert gt.pose().shape == (3,)
    # the same seed gives the same start, conditions and first image
    o1, i1 = env.reset(seed=9)
    o2, i2 = env.reset(seed=9)
    assert i1["conditions"] == i2["conditions"] and np.array_equal(o1["image"], o2["image"])
    env.close()


def test_reset_options_pose_and_conditions():
    env = gym.make("ving/Urban-v0", place_seed=1)
    free = env.unwrapped.ground_truth().free_space
    xy = free.sample(np.random.default_rng(0))[0]
    _, info = env.reset(
        seed=0,
        options={"pose": (xy[0], xy[1], 1.0), "conditions": {"hour": 18.0, "season": "winter"}},
    )
    assert info["conditions"] == {"hour": 18.0, "season": "winter"}
    assert np.allclose(env.unwrapped.ground_truth().pose(), (xy[0], xy[1], 1.0))
    env.close()
