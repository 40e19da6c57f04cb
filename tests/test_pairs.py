import numpy as np

from learner.pairs import (
    cross_neighbours,
    label_all_pairs,
    pair_weights,
    relative_pose,
    sample_frames,
    sample_pairs,
    split_candidates,
    spot_turn_labels,
    spot_turns,
    weigh_share,
)


def test_relative_pose_in_the_first_frame():
    i = np.array([[1.0, 2.0, np.pi / 2]])
    j = np.array([[1.0, 5.0, np.pi]])  # 3 m ahead of i (i faces +y), turned left 90 deg
    assert np.allclose(relative_pose(i, j), [[3.0, 0.0, np.pi / 2]])
    j2 = np.array([[0.0, 2.0, -np.pi]])  # 1 m to i's left
    assert np.allclose(relative_pose(i, j2), [[0.0, 1.0, np.pi / 2]])
    assert np.allclose(relative_pose(j, j), 0)


def test_label_all_pairs_is_alg1():
    ep = np.array([0, 0, 0, 1, 1])
    fr = np.array([0, 10, 70, 3, 4])
    labels, pos, neg, mined = label_all_pairs(ep, fr, d_max=50)
    assert labels[0, 1] == 10 and pos[0, 1]
    assert labels[0, 2] == 50 and pos[0, 2]  # min(j - i, d_max)
    assert labels[1, 1] == 0 and pos[1, 1]
    assert not pos[1, 0] and not neg[1, 0]  # same episode, backwards: no label
    assert neg[0, 3] and neg[4, 2] and labels[0, 3] == 50  # different episodes: negatives at d_max
    assert not (pos & neg).any() and not mined.any()


def test_a_full_turn_on_the_spot_is_labelled_the_short_way_round():
    """An episode drives 2 m, turns a full turn left on the spot in 30 steps, drives on.
    Two frames of the turn 30 deg apart are 2-3 steps apart whichever comes first in time;
    the temporal label said 27 for the frame 330 deg on. Frames either side of the drive,
    and the other episode's, keep the paper's labels."""
    drive = [(0.2 * k, 0.0, 0.0) for k in range(11)]  # frames 0-10: 2 m east
    spin = [(2.0, 0.0, 2 * np.pi * k / 30) for k in range(1, 31)]  # frames 11-40: a turn
    on = [(2.0 + 0.2 * k, 0.0, 0.0) for k in range(1, 11)]  # frames 41-50: on east
    states = np.array(drive + spin + on)
    driven, turned = spot_turns(states)
    assert np.isclose(driven[-1], 4.0) and np.isclose(turned[-1], 2 * np.pi)
    fr = np.array([11, 13, 38, 40, 5, 45, 2])
    ep = np.array([0, 0, 0, 0, 0, 0, 1])
    labels, pos, _, _ = label_all_pairs(ep, fr, d_max=50)
    assert labels[0, 2] == 27  # 12 deg to 336 deg: the temporal count
    h = np.array([states[f, 2] for f in fr[:6]] + [0.0])
    d = np.array([driven[f] for f in fr[:6]] + [0.0])
    t = np.array([turned[f] for f in fr[:6]] + [0.0])
    new, newpos, spot = spot_turn_labels(labels, pos, ep, fr, h, d, t, 50, spot_m=0.3)
    assert new[0, 2] == 3  # 36 deg the short way (right): 3 steps at the turn's rate
    assert new[0, 1] == 2  # the temporal count was right already
    assert new[2, 0] == 3 and newpos[2, 0] and not pos[2, 0]  # back in time: a turn back
    assert new[1, 3] == 3 and new[3, 1] == 3
    assert new[4, 0] == labels[4, 0] and not newpos[0, 4]  # the drive is not a turn
    assert new[0, 5] == labels[0, 5] and not newpos[5, 0]
    assert new[0, 6] == labels[0, 6] and not newpos[0, 6]  # another episode: a negative
    assert spot[0, 2] and spot[2, 0] and not spot[0, 4] and not spot[0, 6]
    w = pair_weights(new, newpos, ~(ep[:, None] == ep[None, :]), 0.5, False, 50)
    shared = weigh_share(w, newpos, spot, 0.4)
    assert np.isclose(shared[newpos].sum(), w[newpos].sum())
    assert np.isclose(shared[spot].sum(), 0.4 * w[newpos].sum())
    assert np.array_equal(shared[~newpos], w[~newpos])


def test_pair_weights_mix_and_balance():
    ep = np.repeat([0, 1], 20)
    fr = np.concatenate([np.arange(20), np.arange(20)])
    labels, pos, neg, _ = label_all_pairs(ep, fr, 10)
    w = pair_weights(labels, pos, neg, 0.3, True, 10)
    assert np.isclose(w[neg].sum(), 0.3) and np.isclose(w[pos].sum(), 0.7)
    per_bin = [w[pos & (labels == b)].sum() for b in range(11)]
    assert np.allclose(per_bin, per_bin[0])
    only_pos = pair_weights(labels, pos, neg, 0.0, False, 10)
    assert only_pos[neg].sum() == 0 and np.isclose(only_pos.sum(), 1.0)


def test_sample_frames_windows_and_successors():
    rng = np.random.default_rng(0)
    lengths = np.array([300, 40, 500, 120])
    ep, fr, succ = sample_frames(lengths, 128, 4, 100, rng)
    assert len(ep) == 128 and len(set(ep)) == 4
    for e in set(ep):
        f = fr[ep == e]
        assert np.all(np.diff(f) >= 0) and f.max() - f.min() < 100 and f.max() < lengths[e]
    ep, fr, succ = sample_frames(lengths, 64, 2, 100, rng, successors=True)
    has = succ >= 0
    assert has.sum() >= 24
    assert np.all(ep[succ[has]] == ep[has]) and np.all(fr[succ[has]] == fr[has] + 1)


def test_sample_pairs_follow_alg1():
    rng = np.random.default_rng(1)
    lengths = np.array([200, 150, 300])
    ei, ti, ej, tj, label, negative = sample_pairs(lengths, 4000, rng, 0.4, 50, balance=True)
    assert abs(negative.mean() - 0.4) < 0.05
    assert np.all(ei[negative] != ej[negative]) and np.all(label[negative] == 50)
    p = ~negative
    assert (
        np.all(ei[p] == ej[p])
        and np.all(tj[p] >= ti[p])
        and np.all(label[p] == np.minimum(tj[p] - ti[p], 50))
    )
    assert np.all(ti < lengths[ei]) and np.all(tj < lengths[ej])
    counts = np.bincount(label[p], minlength=51)
    assert counts.min() > 0.5 * counts.mean()  # balanced over bins
    _, ti2, _, tj2, label2, neg2 = sample_pairs(lengths, 4000, rng, 0.0, 50, balance=False)
    assert not neg2.any() and np.mean(label2 == 50) > 0.5  # natural pairs are mostly far apart


def test_an_anchor_labels_the_two_episodes_through_the_place():
    # episode 0 frame 20 and episode 1 frame 5 show one place; episode 2 is elsewhere
    ep = np.array([0, 0, 0, 1, 1, 1, 2])
    fr = np.array([10, 20, 30, 0, 5, 45, 7])
    labels, pos, neg, mined = label_all_pairs(ep, fr, 50, anchor=(0, 20, 1, 5))
    assert mined[0, 5] and labels[0, 5] == 10 + 40  # 10 steps to the place, 40 on along 1
    assert mined[1, 4] and labels[1, 4] == 0  # the place itself
    assert mined[3, 2] and labels[3, 2] == 5 + 10  # along 1 to the place, then 10 along 0
    assert mined[0, 4] and labels[0, 4] == 10
    assert not mined[2, 4] and not pos[2, 4] and not neg[2, 4]  # both past it: unknown
    assert not mined[4, 0] and not neg[4, 0]  # back in time along 0 after the place: unknown
    assert labels[3, 5] == 45 and pos[3, 5] and not mined[3, 5]  # one episode: Alg. 1
    assert neg[0, 6] and neg[6, 4] and not pos[0, 6]  # the third episode stays a negative
    assert (mined <= pos).all() and not (pos & neg).any()
    # capped at d_max, and with no anchor nothing is mined
    assert label_all_pairs(ep, fr, 30, anchor=(0, 20, 1, 5))[0][0, 5] == 30
    assert not label_all_pairs(ep, fr, 50)[3].any()


def test_a_batch_around_an_anchor_holds_both_places():
    rng = np.random.default_rng(3)
    lengths = np.array([300, 400, 200, 250])
    ep, fr, _ = sample_frames(lengths, 128, 4, 100, rng, around={1: 380, 2: 10})
    assert set(ep) == {0, 1, 2, 3}
    assert fr[ep == 1].min() >= 300 and fr[ep == 1].max() < 400  # clipped to the episode
    assert fr[ep == 2].max() < 100
    assert (fr[ep == 1] <= 380).any() and (fr[ep == 1] >= 380).any()


def test_anchors_are_nearest_neighbours_that_the_frames_verify():
    # three episodes; rows 0 and 3 embed alike and verify, rows 1 and 4 embed alike but
    # the frames do not agree (a look-alike), row 5 alike nothing
    emb = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [0.9, 0.1, 0], [0.1, 0.9, 0], [0, 0, -1]])
    episode = np.array([0, 0, 0, 1, 1, 2])
    frame = np.array([0, 7, 9, 3, 4, 1])
    pairs = cross_neighbours(emb, episode, 1)
    assert {tuple(p) for p in pairs} >= {(0, 3), (1, 4)}
    assert all(episode[a] != episode[b] and a < b for a, b in pairs)
    verified = {(0, 3): 70, (1, 4): 12}
    count = np.array([verified.get((int(a), int(b)), 0) for a, b in pairs])
    got, alike = split_candidates(episode, frame, pairs, count, 60, 0)
    assert got.tolist() == [[0, 0, 1, 3, 70]] and alike.shape == (0, 5)
    got, alike = split_candidates(episode, frame, pairs, count, 60, 15)
    assert [0, 0, 1, 3, 70] not in alike.tolist() and [0, 7, 1, 4, 12] in alike.tolist()
    assert (alike[:, 4] < 15).all()
    got, alike = split_candidates(episode, frame, pairs, np.zeros(len(pairs), int), 60, 0)
    assert got.shape == (0, 5) and alike.shape == (0, 5)


def test_lookalikes_need_features_and_no_frame_joins_many():
    episode = np.array([0, 0, 1, 1, 2])
    frame = np.array([0, 5, 0, 5, 0])
    pairs = np.array([[0, 2], [0, 3], [0, 4], [1, 2], [1, 4]])
    count = np.array([3, 5, 1, 70, 2])
    features = np.array([300, 20, 300, 300, 300])  # row 1 is a blank wall
    anchors, alike = split_candidates(episode, frame, pairs, count, 60, 15)
    assert anchors[:, :4].tolist() == [[0, 5, 1, 0]] and len(alike) == 4
    _, alike = split_candidates(episode, frame, pairs, count, 60, 15, features)
    assert alike[:, :4].tolist() == [[0, 0, 1, 0], [0, 0, 1, 5], [0, 0, 2, 0]]
    _, alike = split_candidates(episode, frame, pairs, count, 60, 15, features, per_frame=2)
    # row 0 joins its two pairs with the fewest matches (1 and 3), not the third (5)
    assert alike[:, :4].tolist() == [[0, 0, 1, 0], [0, 0, 2, 0]]
