import json
import shutil

import pytest

from tests.helpers import collect, write_config
from tests.test_cli import one_line_error, run

SMALL = "place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.1}\ntrain: {batch: 32, eval_pairs: 100}\n"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("learner")
    cfg = write_config(root, SMALL)
    collect(root / "site", "urban", 0.4, cfg, driver="random")
    return root / "site", cfg


def test_train_publishes_a_checkpoint_and_lists_it(capsys, site):
    root, cfg = site
    rc, out, err = run(
        capsys, "train", "--site", str(root), "--steps", "3", "--config", cfg, "--quiet"
    )
    assert rc == 0, err
    ckpts = [d for d in (root / "checkpoints").iterdir() if not d.name.startswith(".")]
    assert len(ckpts) == 1
    card = json.loads((ckpts[0] / "checkpoint.json").read_text())
    assert card["steps"] == 3 and card["data"]["metrics_on"] == "held-out episodes"
    assert set(card["metrics"]) >= {
        "bin_acc",
        "bin_acc_pm2",
        "ordering_acc",
        "negative_recall",
        "pose_err_m",
        "pose_err_rad",
    }
    assert len(card["data"]["held_out_episodes"]) == 1 and len(card["data"]["train_episodes"]) == 3
    assert ckpts[0].name in out and "waiting for data" in out
    rc, out, _ = run(capsys, "models", "--site", str(root))
    assert rc == 0 and ckpts[0].name in out and "compact/late 96x72" in out and "trained" in out
    # finetune from it: the new checkpoint names its parent
    rc, out, err = run(
        capsys,
        "train",
        "--site",
        str(root),
        "--steps",
        "2",
        "--config",
        cfg,
        "--quiet",
        "--from",
        str(ckpts[0]),
    )
    assert rc == 0, err
    cards = [
        json.loads((d / "checkpoint.json").read_text())
        for d in (root / "checkpoints").iterdir()
        if not d.name.startswith(".")
    ]
    assert sorted(c.get("parent") or "" for c in cards) == ["", ckpts[0].name]
    # a checkpoint made for another model config is refused
    rc, _, err = run(
        capsys,
        "train",
        "--site",
        str(root),
        "--steps",
        "2",
        "--config",
        cfg,
        "--quiet",
        "--from",
        str(ckpts[0]),
        "--profile",
        "paper",
    )
    assert rc == 2
    one_line_error(err, "another model config", "encoder 'compact'")
    # ... and so is one that learnt another camera's images
    assert card["train"]["camera_projection"] == "pinhole"
    fisheye = root.parent / "fisheye.yaml"
    fisheye.write_text(
        SMALL.replace(
            "eval_pairs: 100}", "eval_pairs: 100, camera_projection: fisheye, camera_hfov: 170}"
        )
        + "sim: {camera: {projection: fisheye}}\n"
    )
    rc, _, err = run(capsys, "graph", "build", "--site", str(root), "--config", str(fisheye))
    assert rc == 2
    one_line_error(err, "learnt a pinhole camera of 106 deg", "fisheye of 170")


def test_damaged_checkpoint_is_refused(capsys, site, tmp_path):
    root, cfg = site
    src = next(d for d in (root / "checkpoints").iterdir() if not d.name.startswith("."))
    bad = tmp_path / "bad"
    shutil.copytree(src, bad)
    (bad / "model.safetensors").write_bytes(b"\x00" * 100)
    rc, _, err = run(
        capsys,
        "train",
        "--site",
        str(root),
        "--steps",
        "1",
        "--config",
        cfg,
        "--quiet",
        "--from",
        str(bad),
    )
    assert rc == 2
    one_line_error(err, "damaged")


def test_too_little_data(capsys, tmp_path):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(SMALL)
    rc, _, err = run(capsys, "train", "--site", str(tmp_path / "none"), "--steps", "1")
    assert rc == 2
    one_line_error(err, "no site at")
    collect(str(tmp_path / "one"), "park", 0.1, str(cfg), driver="random")
    capsys.readouterr()
    rc, _, err = run(
        capsys,
        "train",
        "--site",
        str(tmp_path / "one"),
        "--steps",
        "1",
        "--config",
        str(cfg),
        "--quiet",
    )
    assert rc == 2
    one_line_error(err, "only 1 episode", "negative mining")
    from memory.index import Index
    from memory.site import Site

    empty = Site.create(tmp_path / "empty")
    Index(empty.index_path)
    rc, _, err = run(capsys, "train", "--site", str(empty.root), "--steps", "1", "--quiet")
    assert rc == 2
    one_line_error(err, "no episodes yet")


def test_unreadable_dataset(capsys, tmp_path):
    cfg = tmp_path / "small.yaml"
    cfg.write_text(SMALL)
    root = tmp_path / "site"
    collect(str(root), "park", 0.3, str(cfg), driver="random")
    capsys.readouterr()
    for f in (root / "dataset" / "videos").rglob("*.mp4"):
        f.write_bytes(b"broken")
    rc, _, err = run(
        capsys, "train", "--site", str(root), "--steps", "1", "--config", str(cfg), "--quiet"
    )
    assert rc == 2
    one_line_error(err, "cannot be read")


def test_training_mines_places_two_episodes_share(capsys, tmp_path):
    """train.anchor_matches: frames of two episodes that the features verify as one place
    (in a small town, episodes keep crossing) are mined, recorded on the card, and truly
    near; their ORB features land in the site's feature cache, which the graph shares."""
    import numpy as np

    from agent.collect import load_truth
    from configs.schema import load_config
    from learner.session import open_store

    small = SMALL.replace("episode_minutes: 0.1", "episode_minutes: 0.25")
    cfg = write_config(
        tmp_path, small.replace("eval_pairs: 100}", "eval_pairs: 100, anchor_matches: 60}")
    )
    root = tmp_path / "site"
    collect(str(root), "urban", 1.5, cfg)
    rc, _, err = run(
        capsys,
        "train",
        "--site",
        str(root),
        "--steps",
        "2",
        "--config",
        cfg,
        "--quiet",
        "--from",
        "pretrained",
    )
    assert rc == 0, err
    ck = next(d for d in (root / "checkpoints").iterdir() if not d.name.startswith("."))
    card = json.loads((ck / "checkpoint.json").read_text())
    mined = card["anchors"]
    assert mined["matches"] == 60 and mined["frames_searched"] > 50, mined
    assert mined["anchors"] > 0 and mined["episode_pairs"] > 0, mined
    train = card["data"]["train_episodes"]
    assert len(list((root / "cache" / "features").rglob("ep*.npz"))) == len(train)
    # every mined place is truly one place, by the sim's truth
    from learner.anchors import site_anchors
    from learner.data import load_episodes
    from learner.session import initial_model

    config = load_config(cfg)
    store = open_store(root, config)
    data = load_episodes(store, (config.model.width, config.model.height))
    data = data.subset([data.ids.index(i) for i in train])
    model, _ = initial_model(config, "pretrained")
    anchors, _, again = site_anchors(store, config, model, data)
    assert again["anchors"] == mined["anchors"]
    rows = {r["id"]: r for r in store.index.episodes()}
    truth = [load_truth(store.site, int(rows[i]["dataset_episode"])) for i in data.ids]
    gap = [np.hypot(*(truth[a][s, :2] - truth[b][t, :2])) for a, s, b, t, _ in anchors]
    assert max(gap) < 5.0, gap


def refused_collect(capsys, tmp_path, config: str, *words) -> None:
    """`ving collect` with the config `config` refuses it in one line, exit 2, no site made."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(config)
    rc, _, err = run(
        capsys, "collect", "--site", str(tmp_path / "no"), "--place", "urban", "--config", str(bad)
    )
    assert rc == 2 and not (tmp_path / "no").exists()
    one_line_error(err, *words)


def test_relit_source_data_trains_beside_a_site(capsys, site, tmp_path):
    """`collect.relight_s` draws the light anew within an episode (each change recorded), and
    `ving train --with SITE` mixes that site's episodes into training."""
    import numpy as np

    from learner.data import load_episodes
    from learner.session import open_store
    from memory.index import Index

    root, cfg = site
    relit = write_config(
        tmp_path, SMALL.replace("episode_minutes: 0.1}", "episode_minutes: 0.1, relight_s: 2.0}")
    )
    refused_collect(capsys, tmp_path, "collect: {relight_s: -1}\n", "relight_s: -1", "below 0")
    collect(tmp_path / "relit", "urban", 0.2, relit, driver="random", seed=3)
    rows = Index(str(tmp_path / "relit" / "index.db")).episodes()
    assert len(rows) == 2
    for r in rows:
        info = json.loads(r["info"])
        lights = info["lights"]
        assert info["relit_every_s"] == 2.0 and len(lights) == 3  # frames 0, 10 and 20
        assert lights[0] == json.loads(r["conditions"])
        assert all(a != b for a, b in zip(lights, lights[1:], strict=False))
    from configs.schema import load_config

    data = load_episodes(open_store(tmp_path / "relit", load_config(relit)), (96, 72))
    for ep in data.episodes:
        im = np.asarray(ep.images[:], dtype=float)
        colour = im.mean(axis=(1, 2))  # the frame's mean colour: the light more than the view
        step = np.linalg.norm(np.diff(colour, axis=0), axis=1)  # step[k]: frame k to k + 1
        others = np.delete(step, [9, 19])
        assert step[9] > 2 * others.max()  # winter to summer at frame 10, both episodes

    def train(*more):
        return run(capsys, "train", "--site", str(root), "--config", cfg, "--quiet", *more)

    rc, _, err = train("--steps", "2", "--with", str(tmp_path / "relit"))
    assert rc == 0, err
    newest = max(
        (d for d in (root / "checkpoints").iterdir() if not d.name.startswith(".")),
        key=lambda d: d.stat().st_mtime,
    )
    card = json.loads((newest / "checkpoint.json").read_text())
    assert card["data"]["extra_episodes"] == 2 and card["data"]["extra_frames"] == 60
    for other, words in ((tmp_path / "nowhere", "no site at"), (root, "is the site being")):
        rc, _, err = train("--steps", "1", "--with", str(other))
        assert rc == 2
        one_line_error(err, words)


def test_a_continuous_collection_goes_on_where_each_episode_stopped(capsys, tmp_path):
    """`collect.continuous`: each episode after the first starts where the last one stopped,
    its index row says so, and the graph's chaining puts its odometry in the first one's
    frame, as the sim's truth has it."""
    import numpy as np

    from configs.schema import load_config
    from learner.data import load_episodes
    from learner.graphs import chained
    from learner.pairs import relative_pose
    from learner.session import open_store
    from memory.index import Index

    refused_collect(capsys, tmp_path, "collect: {continuous: 3}\n", "collect.continuous", "bool")
    cont = write_config(
        tmp_path, SMALL.replace("episode_minutes: 0.1}", "episode_minutes: 0.1, continuous: true}")
    )
    (tmp_path / "a").mkdir()
    for name, cfg in (("cont", cont), ("apart", write_config(tmp_path / "a", SMALL))):
        collect(tmp_path / name, "urban", 0.3, cfg, driver="teleop", seed=3)
    truth = [np.load(tmp_path / "cont" / "truth" / f"{k}.npy") for k in range(3)]
    apart = [np.load(tmp_path / "apart" / "truth" / f"{k}.npy") for k in range(3)]
    rows = {r["id"]: r for r in Index(str(tmp_path / "cont" / "index.db")).episodes()}
    ids = sorted(rows)
    assert len(ids) == 3 and not json.loads(rows[ids[0]]["info"] or "{}")
    for k in (1, 2):
        info = json.loads(rows[ids[k]]["info"])
        assert info["continues"] == ids[k - 1]
        # one control step (at most 0.2 m) from the last frame; apart: anywhere in the place
        assert np.hypot(*(truth[k][0, :2] - truth[k - 1][-1, :2])) < 0.25
        # where it starts, by the last episode's odometry (a little drift and slip)
        rel = relative_pose(truth[k - 1][0], truth[k][0])[0]
        assert np.hypot(*(rel[:2] - info["from_last"][:2])) < 0.5
    assert max(np.hypot(*(apart[k][0, :2] - apart[k - 1][-1, :2])) for k in (1, 2)) > 1.0
    data = load_episodes(open_store(tmp_path / "cont", load_config(cont)), (96, 72))
    odometry = [np.asarray(ep.states, float).reshape(-1, 3) for ep in data.episodes]
    assert chained(data.ids, rows, odometry) == dict.fromkeys(ids, ids[0])
    for k in (1, 2):  # the chain's odometry puts each frame where the truth does (drift aside)
        off = relative_pose(truth[0][0], truth[k]) - odometry[k]
        assert np.abs(off[:, :2]).max() < 1.0
