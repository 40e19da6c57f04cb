import pickle

import cv2
import numpy as np
import pytest

from configs.schema import load_config
from memory.importers import (
    ImportDataError,
    actions_from_odometry,
    import_trajectories,
    read,
    resample,
)


@pytest.fixture
def handle(tmp_path):
    from agent.collect import open_import_site

    return open_import_site(tmp_path / "site", load_config())


def write_gnm(root, n_traj=2, n=12, size=(320, 240), gray=False):
    for k in range(n_traj):
        d = root / f"traj_{k}"
        d.mkdir(parents=True)
        for i in range(n):
            img = np.full((size[1], size[0]) + (() if gray else (3,)), 20 * i % 255, np.uint8)
            cv2.imwrite(str(d / f"{i}.jpg"), img)
        t = np.arange(n) * 0.25
        with open(d / "traj_data.pkl", "wb") as f:
            pickle.dump({"position": np.column_stack([t, np.zeros(n)]), "yaw": np.zeros(n)}, f)


def test_resample_and_actions():
    assert list(resample(11, 10.0, 5.0)) == [0, 2, 4, 6, 8, 10]
    assert list(resample(5, 4.0, 5.0)) == [0, 1, 2, 2, 3, 4]  # a slower source repeats frames
    states = np.array([[0, 0, 0], [0.2, 0, 0], [0.2, 0.2, np.pi / 2]])
    acts = actions_from_odometry(states, 5.0)
    assert np.allclose(acts[0], [1.0, 0.0]) and np.isclose(acts[1, 1], np.pi / 2 * 5)


def test_gnm_folders_any_size_and_grayscale(tmp_path, handle):
    write_gnm(tmp_path / "gnm", size=(320, 240))
    write_gnm(tmp_path / "gnm_gray", n_traj=1, size=(85, 64), gray=True)
    ids = import_trajectories(handle.store, read("gnm", tmp_path / "gnm", 4.0), "gnm", 600)
    ids += import_trajectories(handle.store, read("gnm", tmp_path / "gnm_gray", 4.0), "gnm", 600)
    assert len(ids) == 3 and handle.store.num_episodes() == 3
    rows = handle.index.episodes(kind="import")
    # 12 frames at 4 Hz span 2.75 s: 14 frames at the site's 5 Hz
    assert [r["steps"] for r in rows] == [14, 14, 14]
    from memory.frames import FrameCache

    f = FrameCache(handle.store).get(2)
    assert f.images.shape == (14, 120, 160, 3)
    assert np.allclose(f.states[-1, 0], 2.75, atol=0.26)
    assert np.allclose(f.actions[:5, 0], 1.0, atol=0.3)  # 0.25 m per 0.25 s


def test_kitti_poses(tmp_path, handle):
    root = tmp_path / "kitti"
    (root / "image_2").mkdir(parents=True)
    n = 21
    lines = []
    for i in range(n):
        cv2.imwrite(str(root / "image_2" / f"{i:06d}.png"), np.full((60, 200, 3), 10 * i, np.uint8))
        # driving forward along the camera's z axis, 1 m per frame at 10 Hz, no turn
        m = np.hstack([np.eye(3), [[0.0], [0.0], [1.0 * i]]])
        lines.append(" ".join(f"{v:.6f}" for v in m.ravel()))
    (root / "poses.txt").write_text("\n".join(lines) + "\n")
    ids = import_trajectories(handle.store, read("kitti", root, None), "kitti", 600)
    assert len(ids) == 1
    from memory.frames import FrameCache

    f = FrameCache(handle.store).get(0)
    assert len(f) == 11  # 2 s at 5 Hz
    assert np.allclose(f.states[:, 0], 2.0 * np.arange(11), atol=1e-4) and np.allclose(
        f.states[:, 1:], 0, atol=1e-6
    )
    assert np.allclose(f.actions[:-1, 0], 10.0, atol=1e-3)


def test_lerobot_dataset_directory(tmp_path, handle):
    from agent.collect import open_import_site

    write_gnm(tmp_path / "gnm", n_traj=2, n=8)
    import_trajectories(handle.store, read("gnm", tmp_path / "gnm", 4.0), "gnm", 600)
    other = open_import_site(tmp_path / "other", load_config())
    ids = import_trajectories(
        other.store, read("lerobot", handle.site.dataset, None), "lerobot", 600
    )
    assert len(ids) == 2 and [r["steps"] for r in other.index.episodes()] == [
        r["steps"] for r in handle.index.episodes()
    ]


def test_bad_sources_say_what_and_where(tmp_path, handle):
    with pytest.raises(ImportDataError, match="no such file"):
        list(read("gnm", tmp_path / "missing", None))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ImportDataError, match="no GNM trajectories"):
        list(read("gnm", tmp_path / "empty", None))
    with pytest.raises(ImportDataError, match="no poses.txt"):
        list(read("kitti", tmp_path / "empty", None))
    with pytest.raises(ImportDataError, match="not a LeRobot dataset"):
        list(read("lerobot", tmp_path / "empty", None))
    write_gnm(tmp_path / "gnm", n_traj=2, n=6)
    (tmp_path / "gnm" / "traj_1" / "3.jpg").write_bytes(b"not a jpeg")
    with pytest.raises(ImportDataError, match="3.jpg: missing or not a readable image"):
        import_trajectories(handle.store, read("gnm", tmp_path / "gnm", 4.0), "gnm", 600)
    assert handle.store.num_episodes() == 1  # the trajectory before the broken file is kept
    (tmp_path / "gnm" / "traj_0" / "traj_data.pkl").write_bytes(b"\x00garbage")
    with pytest.raises(ImportDataError, match="not a GNM trajectory file"):
        list(read("gnm", tmp_path / "gnm", 4.0))


def test_import_command(capsys, tmp_path):
    from tests.test_cli import one_line_error, run

    write_gnm(tmp_path / "gnm", n_traj=2, n=10)
    rc, out, err = run(
        capsys,
        "import",
        "--site",
        str(tmp_path / "site"),
        "--format",
        "gnm",
        str(tmp_path / "gnm"),
        "--quiet",
    )
    assert rc == 0, err
    assert "imported 2 episode(s)" in out
    rc, out, _ = run(capsys, "episodes", "--site", str(tmp_path / "site"), "--kind", "import")
    assert out.count("import:gnm") == 2
    rc, _, err = run(
        capsys,
        "import",
        "--site",
        str(tmp_path / "site"),
        "--format",
        "rosbag",
        str(tmp_path / "gnm"),
    )
    assert rc == 2
    one_line_error(err, "unknown format 'rosbag'")
    rc, _, err = run(
        capsys,
        "import",
        "--site",
        str(tmp_path / "site"),
        "--format",
        "kitti",
        str(tmp_path / "gnm"),
    )
    assert rc == 2
    one_line_error(err, "no poses.txt")
