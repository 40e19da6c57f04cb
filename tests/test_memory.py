import json

import networkx as nx
import numpy as np
import pytest
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from memory.episodes import IMAGE_KEY, STATE_KEY, EpisodeStore, MemoryConfig
from memory.frames import FrameCache
from memory.index import Index
from memory.site import Site, SiteError

CFG = MemoryConfig(vcodec="libsvtav1", crf=30, keep_versions=2)


def frame(t, e):
    """A smooth synthetic image whose content encodes (episode, frame)."""
    y, x = np.mgrid[0:120, 0:160]
    img = np.stack([(x + 3 * t) % 256, (y * 2 + 40 * e) % 256, np.full_like(x, 100 + t)], -1)
    return img.astype(np.uint8)


def record(store, e, n=20, kind="explore"):
    ep = store.begin(kind, place="park", seed=e)
    for t in range(n):
        ep.add(frame(t, e), [0.1 * t, float(e), 0.01 * t], [0.5, -0.1 * e])
    return ep.save(outcome="completed", path_length=0.1 * n)


@pytest.fixture
def store(tmp_path):
    site = Site.create(tmp_path / "site")
    return EpisodeStore(site, Index(site.index_path), CFG, (160, 120), 5.0)


def test_index_is_sqlite_in_wal_mode_with_all_tables(tmp_path):
    idx = Index(tmp_path / "index.db")
    assert idx.db.journal_mode == "wal"
    assert {"sites", "episodes", "goals", "missions", "models", "graph_builds"} <= set(
        idx.db.table_names()
    )
    eid = idx.add_episode({"kind": "explore", "status": "saved", "conditions": {"hour": 9.0}})
    assert json.loads(idx.episode(eid)["conditions"]) == {"hour": 9.0}
    assert [r["id"] for r in idx.episodes(kind="explore")] == [eid]
    assert idx.episodes(kind="patrol") == []


def test_the_newest_promoted_model_is_the_last_written_in_its_second(tmp_path):
    """Two checkpoints promoted within one second (a fast finetune after the start was
    adopted): the one written last is the newest, whatever its id's hash sorts as."""
    idx = Index(tmp_path / "index.db")
    row = {"created_at": "2026-12-24T04:33:38+00:00", "promoted": 1}
    idx.db["models"].insert({**row, "id": "20261224-043338-fb2a534e", "decision": "start"})
    idx.db["models"].insert({**row, "id": "20261224-043338-4b0f54a0", "decision": "promoted"})
    assert idx.promoted_model()["id"] == "20261224-043338-4b0f54a0"
    later = {"created_at": "2026-12-24T04:33:39+00:00", "promoted": 1, "decision": "promoted"}
    idx.db["models"].insert({**later, "id": "20261224-043339-00000000"})
    assert idx.promoted_model()["id"] == "20261224-043339-00000000"  # a later second wins
    idx.db["models"].update("20261224-043339-00000000", {"promoted": 0})  # rejected after all
    assert idx.promoted_model()["id"] == "20261224-043338-4b0f54a0"


def test_corrupt_index_is_refused(tmp_path):
    bad = tmp_path / "index.db"
    bad.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(SiteError, match="not a readable SQLite"):
        Index(bad)
    assert bad.read_bytes() == b"this is not sqlite" * 100


def test_saved_episodes_open_with_lerobot(store):
    ids = [record(store, e, n=15 + 5 * e) for e in range(3)]
    rows = store.index.episodes()
    assert [r["id"] for r in rows] == ids
    assert [r["dataset_episode"] for r in rows] == [0, 1, 2]
    assert all(r["status"] == "saved" and r["kind"] == "explore" for r in rows)
    ds = LeRobotDataset(store.repo_id, root=store.site.dataset, video_backend="pyav")
    assert ds.num_episodes == 3 and ds.num_frames == 15 + 20 + 25
    assert set(ds.features) >= {IMAGE_KEY, STATE_KEY, "action"}
    item = ds[15 + 7]  # episode 1, frame 7
    assert np.allclose(item[STATE_KEY].numpy(), [0.7, 1.0, 0.07], atol=1e-6)
    assert np.allclose(item["action"].numpy(), [0.5, -0.1], atol=1e-6)
    assert item["task"] == "explore"
    img = (item[IMAGE_KEY].permute(1, 2, 0).numpy() * 255).astype(float)
    assert np.abs(img - frame(7, 1)).mean() < 10  # video is lossy, not wrong
    # the reader sees exactly the committed versions, the old ones are pruned
    assert store.current_version() == 2
    assert sorted(p.name for p in store.site.versions.glob("v*")) == ["v000001", "v000002"]


def test_discard_and_bad_frames(store):
    ep = store.begin("explore")
    ep.add(frame(0, 0), [0, 0, 0], [0, 0])
    ep.discard()
    assert store.num_episodes() == 0 and store.index.episodes(status=None) == []
    ep = store.begin("practice")
    with pytest.raises(ValueError, match="120x160x3"):
        ep.add(np.zeros((10, 10, 3), np.uint8), [0, 0, 0], [0, 0])
    with pytest.raises(ValueError, match="unknown episode kind"):
        store.begin("picnic")
    with pytest.raises(ValueError, match="at least one frame"):
        store.begin("explore").save()


def test_resume_appends_and_camera_must_match(store):
    record(store, 0)
    again = EpisodeStore(store.site, Index(store.site.index_path), CFG, (160, 120), 5.0)
    record(again, 1)
    assert again.num_episodes() == 2
    with pytest.raises(SiteError, match="160x120"):
        EpisodeStore(store.site, store.index, CFG, (96, 72), 5.0)
    with pytest.raises(SiteError, match="frames/s"):
        EpisodeStore(store.site, store.index, CFG, (160, 120), 10.0)


def test_frame_cache_decodes_each_episode_once(store):
    record(store, 0, n=12)
    record(store, 1, n=9)
    cache = FrameCache(store)
    f = cache.get(1)
    assert f.images.shape == (9, 120, 160, 3) and cache.decoded == 1
    assert np.allclose(f.states[:, 0], 0.1 * np.arange(9), atol=1e-6)
    assert np.abs(f.images[4].astype(float) - frame(4, 1)).mean() < 10
    again = FrameCache(store).get(1)  # a new reader (say the learner) finds it cached
    assert np.array_equal(np.asarray(again.images), np.asarray(f.images))
    small = FrameCache(store, (96, 72))
    assert small.get(0).images.shape == (12, 72, 96, 3)
    with pytest.raises(KeyError):
        cache.get(5)
    g = nx.DiGraph()
    g.add_node(7, dataset_episode=1, frame=4)  # a graph node remembers its episode and frame
    assert np.array_equal(cache.node_image(g, 7), np.asarray(f.images[4]))
    assert cache.node_image(g, 8) is None


def test_a_reader_whose_version_was_removed_reads_the_current_one(store, monkeypatch):
    """The learner decodes while practice saves: the dataset version a read started on can
    be removed (`memory.keep_versions`) before it is read. Episodes never change once
    saved, so the read starts again on the current version; a failure on a version still
    there is raised."""
    import memory.frames as frames

    record(store, 0, n=12)
    record(store, 1, n=9)
    real, roots = frames.decode_episode, []

    def racing(repo_id, root, *a, **k):
        roots.append(root)
        if len(roots) == 1:  # two more saves while this reader was slow: its version goes
            record(store, 2, n=5)
            record(store, 3, n=5)
            assert not root.exists()
            raise FileNotFoundError(root / "meta" / "info.json")
        return real(repo_id, root, *a, **k)

    monkeypatch.setattr(frames, "decode_episode", racing)
    images, states, _ = frames.decode_resized(store, 1, (160, 120))
    assert len(images) == 9 and roots[1] == store.current_root() != roots[0]
    assert np.allclose(states[:, 0], 0.1 * np.arange(9), atol=1e-6)

    def broken(repo_id, root, *a, **k):
        raise ValueError("a damaged episode")

    monkeypatch.setattr(frames, "decode_episode", broken)
    with pytest.raises(ValueError, match="damaged"):
        frames.decode_resized(store, 1, (160, 120))


def test_site_errors(tmp_path):
    with pytest.raises(SiteError, match="no site at"):
        Site.open(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(SiteError, match="not a ving site"):
        Site.open(tmp_path / "empty")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SiteError, match="cannot write site directory"):
        Site.create(blocker / "site")


def test_lerobot_dataset_viz_reads_a_site(store, tmp_path):
    """LeRobot's own viewer tool turns a saved episode into a Rerun recording."""
    import os
    import shutil
    import subprocess

    record(store, 0, n=12)
    tool = shutil.which("lerobot-dataset-viz") or os.path.join(
        os.path.dirname(os.sys.executable), "lerobot-dataset-viz"
    )
    out = tmp_path / "viz"
    cmd = [
        tool,
        "--repo-id",
        store.repo_id,
        "--root",
        str(store.site.dataset),
        "--episode-index",
        "0",
        "--save",
        "1",
        "--output-dir",
        str(out),
        "--num-workers",
        "0",
        "--batch-size",
        "4",
    ]
    p = subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, env={**os.environ, "HF_HUB_OFFLINE": "1"}
    )
    assert p.returncode == 0, p.stderr[-2000:]
    rrd = list(out.glob("*.rrd"))
    assert len(rrd) == 1 and rrd[0].stat().st_size > 10_000
