import json

import cv2
import pytest

from agent.cli import main
from agent.run import OUTCOMES
from tests.helpers import BAD_IMAGES, collect, write_bad_image, write_config
from tests.test_cli import one_line_error, run

SMALL = "place: {size: 24.0, density: 0.5}\ncollect: {episode_minutes: 0.2}\ntrain: {batch: 32, eval_pairs: 100}\nnav: {timeout_s: 6.0}\n"


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    root = tmp_path_factory.mktemp("nav")
    cfg = write_config(root, SMALL)
    collect(root / "site", "urban", 0.6, cfg)
    assert (
        main(["train", "--site", str(root / "site"), "--steps", "3", "--config", cfg, "--quiet"])
        == 0
    )
    return root, str(root / "site"), cfg


def test_graph_build_stats_and_picture(capsys, site):
    root, s, cfg = site
    rc, out, err = run(capsys, "graph", "build", "--site", s, "--config", cfg)
    assert rc == 0, err
    assert "nodes" in out and "published" in out
    png = root / "graph.png"
    rc, out, err = run(capsys, "graph", "stats", "--site", s, "--config", cfg, "--png", str(png))
    assert rc == 0, err
    assert "components" in out and "have true positions" in out and "by the sim's truth" in out
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 100


def test_a_build_with_turn_radius_joins_turns_on_the_spot_from_odometry(site):
    """`graph.turn_radius`: the learner's build hands the episodes' recorded odometry to the
    graph; its turn edges join nodes of one episode that truly stand near each other,
    facing other ways."""
    from dataclasses import replace

    import numpy as np

    from configs.schema import load_config
    from learner.graphs import rebuild_graph
    from memory import graph as graph_io

    root, s, cfg = site
    config = load_config(cfg)
    config = replace(config, graph=replace(config.graph, turn_radius=1.5))
    g, _, _ = graph_io.load(rebuild_graph(s, config)["path"])
    turns = [(a, b, d) for a, b, d in g.edges(data=True) if d["kind"] == "turn"]
    assert turns
    truth = {}
    for a, b, d in turns:
        na, nb = g.nodes[a], g.nodes[b]
        assert na["episode"] == nb["episode"] and abs(d["turn"]) > np.radians(60)
        de = na["dataset_episode"]
        truth.setdefault(de, np.load(f"{s}/truth/{de}.npy"))
        pa, pb = truth[de][na["frame"]], truth[de][nb["frame"]]
        assert np.hypot(*(pa[:2] - pb[:2])) < 1.5 + 0.5  # odometry drifts a little
        true_turn = (pb[2] - pa[2] + np.pi) % (2 * np.pi) - np.pi
        assert abs(true_turn - d["turn"]) < 0.3


def test_graph_build_stores_the_nodes_features(capsys, site):
    """The learner computes the nodes' ORB features with the build, so that the actor does
    not: they are the frames' own, and settings they were not made with are not used."""
    from dataclasses import replace

    import numpy as np

    from agent.geometry import NodeFeatures, for_site
    from configs.schema import load_config
    from learner.graphs import EpisodeFeatures, graph_path
    from learner.session import open_store
    from memory import graph as graph_io

    root, s, cfg = site
    rc, _, err = run(capsys, "graph", "build", "--site", s, "--config", cfg)
    assert rc == 0, err
    config = load_config(cfg)
    path = graph_path(s)
    g, _, meta = graph_io.load(path)
    assert (path / "features.npz").exists() and meta["path"] == str(path)
    store = open_store(s, config)
    geo, feats = for_site(config, store, g, path)
    assert isinstance(feats, NodeFeatures) and feats.stored and len(feats.known) == len(g)
    # every frame's features are cached per episode, not the camera-size frames: a rebuild
    # runs no ORB on an episode it has seen
    episodes = {int(d["dataset_episode"]) for _, d in g.nodes(data=True)}
    cache = EpisodeFeatures(store, geo)
    assert {p.name for p in cache.dir.glob("ep*.npz")} >= {cache.path(e).name for e in episodes}
    assert not list((store.site.cache / "frames").glob("*_160x120.npy"))
    n0, d0 = next(iter(g.nodes(data=True)))
    again = cache.get(int(d0["dataset_episode"]))[int(d0["frame"])]
    assert cache.computed == 0 and np.array_equal(again.descriptors, feats(n0).descriptors)
    fresh = NodeFeatures(geo, feats.node_image)  # from the frames themselves
    for n in list(g.nodes)[:: max(1, len(g) // 5)]:
        a, b = feats(n), fresh(n)
        assert (a is None) == (b is None)
        if a is not None:
            assert np.array_equal(a.points, b.points)
            assert np.array_equal(a.descriptors, b.descriptors)
    other = replace(config, nav=replace(config.nav, geometry_features=123))
    assert not for_site(other, open_store(s, config), g, path)[1].stored  # computed as needed


def test_navigate_records_an_episode(capsys, site):
    root, s, cfg = site
    run(capsys, "graph", "build", "--site", s, "--config", cfg)
    rc, out, err = run(
        capsys, "navigate", "--site", s, "--goal", "3", "--config", cfg, "--seed", "2"
    )
    assert rc in (0, 1), err
    assert "episode" in out
    from memory.index import Index

    rows = Index(root / "site" / "index.db").episodes(kind="navigate")
    assert (
        rows and rows[-1]["outcome"] in OUTCOMES and rows[-1]["graph_id"] and rows[-1]["model_id"]
    )
    assert json.loads(rows[-1]["info"])["goal"] == "3"


def test_the_graph_leaves_out_the_trips_that_did_not_reach_their_goal(capsys, site):
    """`graph.trips`: exploration always; of the robot's own trips, all, those that reached
    their goal (the default), or none."""
    from configs.schema import load_config
    from learner.graphs import rebuild_graph
    from memory import graph as graph_io
    from memory.index import Index

    root, s, cfg = site
    index = Index(root / "site" / "index.db")
    if not index.episodes(kind="navigate"):
        run(capsys, "graph", "build", "--site", s, "--config", cfg)
        run(capsys, "navigate", "--site", s, "--goal", "3", "--config", cfg, "--seed", "2")
    trip = index.episodes(kind="navigate")[-1]
    explored = {r["id"] for r in index.episodes(kind="explore")}

    def episodes(trips: str) -> set:
        built = rebuild_graph(s, load_config(cfg, overrides={"graph": {"trips": trips}}))
        g, _, meta = graph_io.load(built["path"])
        assert meta["config"]["trips"] == trips
        return {a["episode"] for _, a in g.nodes(data=True)}

    assert episodes("all") == explored | {trip["id"]}
    assert episodes("none") == explored
    index.db["episodes"].update(trip["id"], {"outcome": "timeout"})
    assert episodes("reached") == explored
    index.db["episodes"].update(trip["id"], {"outcome": "reached"})
    assert episodes("reached") == explored | {trip["id"]}
    index.db["episodes"].update(trip["id"], {"outcome": trip["outcome"]})


@pytest.mark.parametrize("content, words", BAD_IMAGES)
def test_bad_goal_images(capsys, site, tmp_path, content, words):
    root, s, cfg = site
    run(capsys, "graph", "build", "--site", s, "--config", cfg)
    goal = write_bad_image(tmp_path / "goal.png", content)
    rc, _, err = run(capsys, "navigate", "--site", s, "--goal", str(goal), "--config", cfg)
    assert rc == 2
    one_line_error(err, words)


def test_no_graph_and_unknown_node(capsys, site, tmp_path):
    root, s, cfg = site
    run(capsys, "graph", "build", "--site", s, "--config", cfg)
    rc, _, err = run(capsys, "navigate", "--site", s, "--goal", "99999", "--config", cfg)
    assert rc == 2
    one_line_error(err, "not in the graph")
    other = tmp_path / "other"
    collect(str(other), "park", 0.1, cfg, driver="random")
    capsys.readouterr()
    rc, _, err = run(capsys, "navigate", "--site", str(other), "--goal", "1", "--config", cfg)
    assert rc == 2
    one_line_error(err, "no graph yet")
