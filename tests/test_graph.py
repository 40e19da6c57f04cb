import json

import networkx as nx
import numpy as np
import pytest

from agent.navigate import compose
from learner.graphs import chained
from learner.pairs import relative_pose
from memory import graph as G

CFG = G.GraphConfig(
    sparsify_threshold=5.0,
    edge_cutoff=15.0,
    cross_edge_cutoff=15.0,
    sequence_check=1,
    temporal_window=3,
    neighbours=6,
    dense=False,
    dense_stride=1,
)


class Corridor:
    """A one-way corridor: T(a, b) = metres from a to b ahead, 50 (d_max) behind."""

    def __init__(self, pos):
        self.pos = np.asarray(pos, float)

    def __call__(self, a, b):
        d = self.pos[b] - self.pos[a]
        return np.where(d >= 0, d, 50.0)


def embed(pos):
    p = np.asarray(pos, float)
    return np.stack(
        [np.cos(p * 0.05), np.sin(p * 0.05), np.cos(p * 0.011), np.sin(p * 0.011)], 1
    ).astype(np.float32)


def corridor(episodes=2, n=100, speeds=(1.0, 0.8)):
    pos, frames = [], []
    for e in range(episodes):
        for t in range(n):
            pos.append(t * speeds[e % len(speeds)])
            frames.append({"episode": e, "dataset_episode": e, "frame": t})
    return np.array(pos), frames


def test_sparsify_keeps_one_observation_per_threshold():
    score = Corridor(np.arange(100.0))
    kept = G.sparsify_episode(score, np.arange(100), 5.0)
    assert kept == list(range(0, 100, 5))
    assert len(G.sparsify_episode(score, np.arange(100), 20.0)) == 5
    assert G.sparsify_episode(score, np.arange(0), 5.0) == []


def test_pruned_graph_merges_episodes_and_cuts_long_edges():
    pos, frames = corridor()
    g = G.build_graph(Corridor(pos), embed(pos), frames, CFG)
    # the second episode covers the same corridor: it adds (almost) nothing
    assert 18 <= g.number_of_nodes() <= 26
    assert all(d["weight"] < CFG.edge_cutoff for _, _, d in g.edges(data=True))
    assert all(pos[b] >= pos[a] for a, b in g.edges)  # no edge T calls untraversable
    start = min(g.nodes, key=lambda n: pos[n])
    end = max(g.nodes, key=lambda n: pos[n])
    d = nx.dijkstra_path_length(g, start, end)
    assert (
        pos[end] - pos[start] - 1e-6 <= d <= pos[end] - pos[start] + 1e-6
    )  # exact along the corridor


def test_edges_of_one_episode_carry_its_odometry():
    # the second episode starts half way along the first and drives on past its end
    pos, frames = corridor()
    pos[100:] = 50.0 + np.arange(100)
    # each episode's odometry: its own zero, facing north (+y) down the corridor
    start = np.array([0.0 if f["episode"] == 0 else 7.0 for f in frames])
    odometry = np.stack([start, pos - 50.0 * (start > 0), np.full(len(pos), np.pi / 2)], 1)
    g = G.build_graph(Corridor(pos), embed(pos), frames, CFG, odometry=odometry)
    one = {(a, b) for a, b in g.edges if frames[a]["episode"] == frames[b]["episode"]}
    same = [(a, b) for a, b in one if g[a][b]["kind"] == "along"]
    across = [(a, b) for a, b in g.edges if (a, b) not in one]
    assert same and across
    for a, b in same:  # the far end straight ahead in the near end's frame, as driven
        assert g[a][b]["rel"] == pytest.approx([pos[b] - pos[a], 0.0, 0.0], abs=2e-3)
    assert not any("rel" in g[a][b] for a, b in across)
    assert (
        "rel"
        not in next(iter(G.build_graph(Corridor(pos), embed(pos), frames, CFG).edges(data=True)))[2]
    )
    rng = np.random.default_rng(3)
    for a, b in rng.uniform(-4, 4, (20, 2, 3)):  # the navigator's compose undoes it
        back = compose(a, relative_pose(a, b)[0])
        assert back[:2] == pytest.approx(b[:2]) and np.cos(back[2] - b[2]) == pytest.approx(1.0)


def test_dense_graph_is_the_no_pruning_ablation():
    pos, frames = corridor(n=30)
    dense = G.build_graph(
        Corridor(pos),
        embed(pos),
        frames,
        G.GraphConfig(**{**CFG.__dict__, "dense": True, "dense_stride": 1}),
    )
    n = dense.number_of_nodes()
    assert n == 60 and dense.number_of_edges() == n * (n - 1)


def test_candidate_edges_grow_linearly():
    counts = []
    for n in (200, 400, 800):
        pos, frames = corridor(episodes=1, n=n, speeds=(1.0,))
        g = G.build_graph(
            Corridor(pos),
            embed(pos),
            frames,
            G.GraphConfig(**{**CFG.__dict__, "sparsify_threshold": 0.5}),
        )
        counts.append(g.number_of_edges() / g.number_of_nodes())
    assert max(counts) <= 2 * (CFG.temporal_window + CFG.neighbours)
    assert counts[-1] < 1.5 * counts[0]


def test_nearest_neighbours_in_embedding_space():
    pos = np.arange(50.0)
    nn_idx = G.nearest(embed(pos), 2)
    assert set(nn_idx[10]) == {9, 11}
    assert 20 not in nn_idx[20]
    near = G.nearest(embed(pos), 2, exclude=lambda rows: np.abs(rows[:, None] - pos[None]) <= 1)
    assert set(near[10]) == {8, 12}  # the excluded neighbours give way to the next ones
    tiny = G.nearest(embed(pos[:3]), 2, exclude=lambda rows: np.ones((len(rows), 3), bool))
    assert (tiny == -1).all()  # nothing left to return


def test_save_load_and_damage(tmp_path):
    pos, frames = corridor(n=40)
    emb = embed(pos)
    g = G.build_graph(Corridor(pos), emb, frames, CFG)
    gid, path = G.save(g, emb, tmp_path / "graph", {"checkpoint": "x"})
    assert G.latest(tmp_path / "graph") == path and not list((tmp_path / "graph").glob(".tmp-*"))
    h, e2, meta = G.load(path)
    assert h.number_of_nodes() == g.number_of_nodes() and h.number_of_edges() == g.number_of_edges()
    assert meta["nodes"] == g.number_of_nodes() and meta["checkpoint"] == "x"
    for k in h.nodes:  # nodes are rows of the embedding file and remember their observation
        assert np.allclose(e2[k], emb[h.nodes[k]["observation"]])
        assert h.nodes[k]["episode"] == frames[h.nodes[k]["observation"]]["episode"]
    json.loads((path / "graph.json").read_text())  # plain node-link JSON
    np.save(path / "embeddings.npy", e2[:-1])
    with pytest.raises(G.GraphError, match="damaged"):
        G.load(path)


def twin_corridors(twin: dict):
    """Episodes 0 and 2 drive one corridor (2 at 0.8 the speed), episode 1 another one
    1000 m away; `twin` maps observations that look alike (the same view) to each other:
    T of a pair is the least over either end seen as its twin. Returns pos, frames, score."""
    pos, frames = [], []
    for e, (offset, speed) in enumerate([(0.0, 1.0), (1000.0, 1.0), (0.0, 0.8)]):
        for t in range(100):
            pos.append(offset + t * speed)
            frames.append({"episode": e, "dataset_episode": e, "frame": t})
    pos = np.array(pos)
    corridor = Corridor(pos)

    def base(a, b):
        return np.where(np.abs(pos[b] - pos[a]) > 500, 50.0, corridor(a, b))

    def score(a, b):  # T sees images: a twin's view matches what either place matches
        a, b = np.asarray(a), np.asarray(b)
        ta = np.array([twin.get(int(x), int(x)) for x in a])
        tb = np.array([twin.get(int(x), int(x)) for x in b])
        return np.minimum.reduce([base(a, b), base(ta, b), base(a, tb), base(ta, tb)])

    return pos, frames, score


def test_sequence_check_rejects_a_look_alike_and_keeps_a_true_crossing():
    """Episodes 0 and 2 drive one corridor (2 at another speed), episode 1 another corridor
    far away. One view of episode 1 looks exactly like one of episode 0 (T says 1 step both
    ways, the same embedding): without the sequence check the two corridors are tied
    together there; with it they are not, while episodes 0 and 2 still share nodes."""
    pos, frames, score = twin_corridors({40: 140, 140: 40})
    emb = embed(pos)
    emb[140] = emb[40]
    comps = {}
    for s in (0, 1):
        g = G.build_graph(
            score, emb, frames, G.GraphConfig(**{**CFG.__dict__, "sequence_check": s})
        )
        comps[s] = [{frames[n]["episode"] for n in c} for c in nx.weakly_connected_components(g)]
    assert any(c >= {0, 1} for c in comps[0])  # the look-alike ties the corridors together
    assert not any(c >= {0, 1} for c in comps[1])  # the sequence check does not
    # the true overlap still joins its episodes: episode 2 is merged into episode 0's nodes,
    # and what it adds past their end hangs on them
    assert sum(frames[n]["episode"] == 2 for n in g) <= 3
    assert not any(c == {2} for c in comps[1])


def test_verified_merges_and_shortcuts_keep_a_stretch_of_look_alikes_apart():
    """Episode 1, a corridor far away, looks exactly like episode 0 for 30 frames, too
    long a stretch for the sequence check: T merges and joins the two corridors there. With
    `merge_matches` and `shortcut_matches` those links need the frames' agreeing matches,
    which only one place has: the corridors stay apart, and episode 2, the first corridor
    again at another speed, is still merged into episode 0's nodes."""
    twin = {t: 100 + t for t in range(30, 61)} | {100 + t: t for t in range(30, 61)}
    pos, frames, score = twin_corridors(twin)

    def matches(a, b):  # the features' arrangement: the same place only
        return 50 if abs(pos[a] - pos[b]) < 5 else 0

    emb = embed(pos)
    emb[130:161] = emb[30:61]
    comps = {}
    for cross in (False, True):
        need = 40 if cross else 0
        cfg = G.GraphConfig(
            **{
                **CFG.__dict__,
                "verify_matches": 40,
                "merge_matches": need,
                "shortcut_matches": need,
            }
        )
        g = G.build_graph(score, emb, frames, cfg, matches)
        comps[cross] = [
            {frames[n]["episode"] for n in c} for c in nx.weakly_connected_components(g)
        ]
    assert any(c >= {0, 1} for c in comps[False])  # T and the sequence check are fooled
    assert not any(c >= {0, 1} for c in comps[True])
    assert sum(frames[n]["episode"] == 2 for n in g) <= 3  # the true overlap still merges
    assert not any(c == {2} for c in comps[True])


def test_frames_verify_the_shortcuts_t_doubts_and_not_a_look_alike():
    """Episodes 0 and 2 drive one corridor, episode 1 a look-alike far away (the same
    embeddings as episode 0). T doubts every cross-episode pair (14 steps one way, 50 back):
    no shortcut passes T's both-way test. The frames' matches (50 for views of one place
    within 2 m, none for the look-alike) join episodes 0 and 2 and only them, once per pair."""
    pos, frames = [], []
    for e, offset in enumerate([0.0, 1000.0, 0.0]):
        for t in range(60):
            pos.append(offset + t * (1.0 if e != 2 else 0.9))
            frames.append({"episode": e, "dataset_episode": e, "frame": t})
    pos, ep = np.array(pos), np.array([f["episode"] for f in frames])
    corridor = Corridor(pos)

    def score(a, b):
        a, b = np.asarray(a), np.asarray(b)
        cross = np.where(a < b, 14.0, 50.0)
        return np.where(ep[a] == ep[b], corridor(a, b), cross)

    asked = []

    def matches(a, b):
        asked.append((a, b))
        same = {ep[a], ep[b]} == {0, 2} and abs(pos[a] - pos[b]) < 2
        return 50 if same else 0

    emb = embed(np.where(ep == 1, pos - 1000.0, pos))
    cfg = G.GraphConfig(**{**CFG.__dict__, "edge_cutoff": 20.0, "cross_edge_cutoff": 10.0})

    def joined(g):
        return {tuple(sorted({ep[u], ep[v]})) for u, v in g.edges if ep[u] != ep[v]}

    plain = G.build_graph(
        score, emb, frames, G.GraphConfig(**{**cfg.__dict__, "verify_matches": 40})
    )
    assert joined(plain) == set()  # no matcher: T's doubt stands
    off = G.build_graph(score, emb, frames, cfg, matches)  # verify_matches 0: off
    assert joined(off) == set() and not asked
    g = G.build_graph(
        score, emb, frames, G.GraphConfig(**{**cfg.__dict__, "verify_matches": 40}), matches
    )
    assert joined(g) == {(0, 2)}  # the corridor's two passes, never the look-alike
    verified = [(u, v, d) for u, v, d in g.edges(data=True) if d["kind"] == "verified"]
    assert verified and all(d["weight"] == 14.0 for *_, d in verified)  # T's weight ...
    assert all(u < v for u, v, _ in verified)  # ... the way T calls traversable only
    assert all(abs(pos[u] - pos[v]) < 2 for u, v, _ in verified)
    assert len(asked) == len({tuple(sorted(p)) for p in asked})  # a pair matched once


class OutAndBack:
    """One episode down a street and back (0.5 m a frame, turning round at 50 m): T sees
    ahead along the drive only; the views out and back have nothing in common."""

    def __init__(self, n=200):
        self.s = 0.5 * np.arange(n)  # metres driven

    def __call__(self, a, b):
        d = self.s[b] - self.s[a]
        return np.where(d >= 0, d, 50.0)


def test_turn_edges_join_a_street_driven_both_ways():
    T = OutAndBack()
    s = T.s
    x = np.where(s <= 50, s, 100 - s)  # where the robot is along the street
    odometry = np.stack([x, np.zeros_like(x), np.where(s <= 50, 0.0, np.pi)], 1)
    frames = [{"episode": 0, "dataset_episode": 0, "frame": t} for t in range(len(s))]
    emb = embed(s * 10)
    plain = G.build_graph(T, emb, frames, CFG, odometry=odometry)  # turn_radius 0: off
    back = min((n for n in plain if s[n] > 50), key=lambda n: abs(x[n] - 10))
    out = min((n for n in plain if s[n] <= 50), key=lambda n: abs(x[n] - 10))
    with pytest.raises(nx.NetworkXNoPath):  # no episode drove from the way back to the way out
        nx.dijkstra_path_length(plain, back, out)
    turning = G.GraphConfig(**{**CFG.__dict__, "turn_radius": 1.5, "turn_path": 200.0})
    g = G.build_graph(T, emb, frames, turning, odometry=odometry)
    turns = [(a, b, w) for a, b, w in g.edges(data="weight") if g[a][b]["kind"] == "turn"]
    assert turns and all(
        abs(x[a] - x[b]) < 1.5 and (s[a] <= 50) != (s[b] <= 50) for a, b, _ in turns
    )
    # half a turn (10 steps) plus under 1.5 m at 2 frames a metre
    assert all(10.0 <= w <= 10.0 + 2 * 1.5 + 1e-6 for *_, w in turns)
    assert nx.dijkstra_path_length(g, back, out) <= 13.0  # turn round where it stands
    assert nx.dijkstra_path_length(g, out, back) <= 13.0
    # odometry drifts with distance: only nodes the episode drove at most turn_path apart
    near = G.build_graph(
        T,
        emb,
        frames,
        turning.__class__(**{**turning.__dict__, "turn_path": 30.0}),
        odometry=odometry,
    )
    kept = [(a, b) for a, b, k in near.edges(data="kind") if k == "turn"]
    assert kept and all(abs(s[a] - s[b]) <= 30.0 for a, b in kept)
    assert not near.has_edge(back, out)
    # each episode's odometry starts at its own zero: never across episodes
    two = frames + [{"episode": 1, "dataset_episode": 1, "frame": t} for t in range(len(s))]
    T2 = OutAndBack(2 * len(s))
    T2.s = np.r_[s, s]
    g2 = G.build_graph(T2, np.r_[emb, emb + 100], two, turning, odometry=np.r_[odometry, odometry])
    assert all(
        two[a]["episode"] == two[b]["episode"] for a, b, k in g2.edges(data="kind") if k == "turn"
    )


def test_an_episode_going_on_from_the_last_is_one_drive_to_the_graph():
    # the street out and back, cut into two episodes where it turns round (51 m driven):
    # the second starts where the first stopped, its odometry from its own zero
    T = OutAndBack()
    s = T.s
    x = np.where(s <= 50, s, 100 - s)
    truth = np.stack([x, np.zeros_like(x), np.where(s <= 50, 0.0, np.pi)], 1)
    cut = 102
    odometry = [truth[:cut].copy(), relative_pose(truth[cut], truth[cut:])]
    rows = {
        1: {"info": None},
        2: {"info": json.dumps({"continues": 1, "from_last": truth[cut].tolist()})},
    }
    frames = [{"episode": 1, "dataset_episode": 0, "frame": t} for t in range(cut)]
    frames += [{"episode": 2, "dataset_episode": 1, "frame": t} for t in range(len(s) - cut)]
    emb = embed(s * 10)
    turning = G.GraphConfig(**{**CFG.__dict__, "turn_radius": 1.5, "turn_path": 200.0})
    apart = G.build_graph(T, emb, frames, turning, odometry=np.concatenate(odometry))
    back = min((n for n in apart if s[n] > 50), key=lambda n: abs(x[n] - 10))
    out = min((n for n in apart if s[n] <= 50), key=lambda n: abs(x[n] - 10))
    with pytest.raises(nx.NetworkXNoPath):  # each episode on its own cannot turn round
        nx.dijkstra_path_length(apart, back, out)
    chain = chained([1, 2], rows, odometry)
    assert chain == {1: 1, 2: 1}
    assert np.allclose(relative_pose(truth[cut:], odometry[1]), 0, atol=1e-6)  # the first's frame
    linked = [{**f, "chain": chain[f["episode"]]} for f in frames]
    g = G.build_graph(T, emb, linked, turning, odometry=np.concatenate(odometry))
    back = min((n for n in g if s[n] > 50), key=lambda n: abs(x[n] - 10))
    out = min((n for n in g if s[n] <= 50), key=lambda n: abs(x[n] - 10))
    assert nx.dijkstra_path_length(g, back, out) <= 13.0  # turn round where it stands
    across = [
        (a, b, k)
        for a, b, k in g.edges(data=True)
        if linked[a]["episode"] != linked[b]["episode"] and k["kind"] in ("along", "turn")
    ]
    assert across
    for a, b, k in across:  # their odometry, as the drive went
        assert np.allclose(k["rel"], relative_pose(truth[a], truth[b])[0], atol=2e-3)
    # a continuation of an episode that is not the one just before it is not chained
    odometry = [truth[:cut].copy(), relative_pose(truth[cut], truth[cut:])]
    rows[3] = {"info": None}
    assert chained([1, 3, 2], rows, [odometry[0], truth[:5].copy(), odometry[1]]) == {}
    assert chained([2], rows, [odometry[1]]) == {}


def test_back_steps_weigh_an_edge_against_the_drive_by_the_drive_and_a_turn_round():
    # T as trained: metres ahead; back in time an untrained guess, cheaper than the way on
    pos = np.arange(100.0)
    frames = [{"episode": 0, "dataset_episode": 0, "frame": t} for t in range(100)]

    def score(a, b):
        d = pos[b] - pos[a]
        return np.where(d >= 0, d, -0.5 * d)

    guessed = G.build_graph(score, embed(pos), frames, CFG)
    back = [(a, b) for a, b in guessed.edges if pos[b] < pos[a]]
    assert back and all(guessed[a][b]["weight"] == 0.5 * (pos[a] - pos[b]) for a, b in back)
    turned = G.build_graph(
        score, embed(pos), frames, G.GraphConfig(**{**CFG.__dict__, "back_steps": 20.0})
    )
    assert set(turned.nodes) == set(guessed.nodes)
    for a, b, w in turned.edges(data="weight"):
        if pos[b] > pos[a]:  # the way the episode drove: T's own word, as before
            assert w == guessed[a][b]["weight"]
        else:  # back: kept where T keeps the way on, at its cost and a turn round
            assert turned.has_edge(b, a) and w == turned[b][a]["weight"] + 20.0
    # an edge T keeps only by its guess back (15 m on is past the 15-step cutoff) goes
    assert len([e for e in turned.edges if pos[e[1]] < pos[e[0]]]) < len(back)
    start, end = min(turned.nodes), max(turned.nodes)
    assert nx.dijkstra_path_length(turned, end, start) > nx.dijkstra_path_length(turned, start, end)
    assert nx.dijkstra_path_length(guessed, end, start) < nx.dijkstra_path_length(
        guessed, start, end
    )


def test_back_fill_gives_the_way_back_between_parts_kept_one_way():
    # two episodes down one corridor, the second from its middle on; T as trained ahead,
    # and back in time a guess: on the first episode's first half one it cuts (d_max), so
    # that stretch can be left but never entered again; further on a dear one, which keeps
    # the way back of near pairs only
    pos = np.concatenate([np.arange(60.0), np.arange(30.0, 60.0) + 0.1])
    frames = [{"episode": 0, "dataset_episode": 0, "frame": t} for t in range(60)]
    frames += [{"episode": 1, "dataset_episode": 1, "frame": t} for t in range(30)]

    def score(a, b):
        d = pos[b] - pos[a]
        return np.where(d >= 0, d, np.where(np.minimum(pos[a], pos[b]) < 30, 50.0, -1.6 * d))

    plain = G.build_graph(score, embed(pos), frames, CFG)
    filled = G.build_graph(
        score, embed(pos), frames, G.GraphConfig(**{**CFG.__dict__, "back_fill": 20.0})
    )
    start = min(plain.nodes, key=lambda n: pos[n])
    end = max(plain.nodes, key=lambda n: pos[n])
    assert nx.has_path(plain, start, end) and not nx.has_path(plain, end, start)
    assert set(filled.nodes) == set(plain.nodes) and nx.is_strongly_connected(filled)
    added = [(a, b) for a, b in filled.edges if not plain.has_edge(a, b)]
    assert added
    for a, b in filled.edges:
        k = filled[a][b]
        if plain.has_edge(a, b):  # every edge kept as it was
            assert k["weight"] == plain[a][b]["weight"]
        else:  # new: the way back of an along edge kept one way, dearer by the fill
            assert k["kind"] == "along" and plain[b][a]["kind"] == "along"
            assert k["weight"] == pytest.approx(plain[b][a]["weight"] + 20.0, abs=1e-3)
            assert min(pos[a], pos[b]) < 30  # into the stretch that was a dead end
    # an edge kept one way inside the part that holds together gets no way back
    inside = [
        (a, b) for a, b in plain.edges if min(pos[a], pos[b]) > 30 and not plain.has_edge(b, a)
    ]
    assert inside and not any(filled.has_edge(b, a) for a, b in inside)
    # the way back costs more than the way on it mirrors
    assert nx.dijkstra_path_length(filled, end, start) > nx.dijkstra_path_length(filled, start, end)
    # with the episodes' odometry (down the corridor, facing along it), the way back
    # carries it too: the far end behind
    odometry = np.stack([pos, np.zeros_like(pos), np.zeros_like(pos)], axis=1)
    driven = G.build_graph(
        score,
        embed(pos),
        frames,
        G.GraphConfig(**{**CFG.__dict__, "back_fill": 20.0}),
        odometry=odometry,
    )
    for a, b in added:
        assert np.allclose(driven[a][b]["rel"], [pos[b] - pos[a], 0.0, 0.0], atol=1e-3)


def test_keep_driven_keeps_a_step_the_episode_drove_where_t_cuts_it():
    # one episode down a corridor; at frame 50 its view changes all at once (passing close
    # by a tree, say), and T calls the views before it far from those after (the view
    # changed, not the place)
    pos = np.arange(100.0)
    frames = [{"episode": 0, "dataset_episode": 0, "frame": t} for t in range(100)]

    def score(a, b):
        d = Corridor(pos)(a, b)
        return np.where((pos[a] < 50) & (pos[b] >= 50), 50.0, d)  # across it: "far"

    cut = G.build_graph(score, embed(pos), frames, CFG)
    start, end = min(cut.nodes), max(cut.nodes)
    assert not nx.has_path(cut, start, end)  # the paper's rule: two parts, no way on
    kept = G.build_graph(
        score, embed(pos), frames, G.GraphConfig(**{**CFG.__dict__, "keep_driven": True})
    )
    assert set(kept.nodes) == set(cut.nodes)
    new = [(a, b) for a, b in kept.edges if not cut.has_edge(a, b)]
    assert len(new) == 1  # the episode's one step across it, the way it drove
    ((a, b),) = new
    assert pos[a] < 50 <= pos[b] and b - a < CFG.edge_cutoff
    assert kept[a][b]["weight"] == CFG.edge_cutoff and kept[a][b]["kind"] == "along"
    assert nx.has_path(kept, start, end) and not nx.has_path(kept, end, start)
    # a step that took edge_cutoff frames or more is T's to judge, driven or not
    sparse = [f | {"frame": 20 * f["frame"]} for f in frames]
    far = G.build_graph(
        score, embed(pos), sparse, G.GraphConfig(**{**CFG.__dict__, "keep_driven": True})
    )
    assert set(far.edges) == set(cut.edges)
