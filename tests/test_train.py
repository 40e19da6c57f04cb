import dataclasses

import numpy as np
import pytest
import torch

from configs.schema import load_config
from learner.metrics import offline_metrics
from learner.pairs import label_all_pairs, pair_weights, weigh_hard
from learner.train import Trainer
from memory.frames import EpisodeFrames
from models.config import ModelConfig
from models.networks import ViNGNet
from tests.helpers_learning import synthetic_episodes


def setup(fusion="late", **train):
    torch.manual_seed(0)
    config = load_config()
    # no lighting jitter: these synthetic episodes differ by colour alone
    tc = dataclasses.replace(
        config.train, batch=64, span=120, lr=1e-3, eval_pairs=600, augment=0.0, **train
    )
    model = ViNGNet(ModelConfig("compact", fusion, 48, 36, 64, 64, 20, [16, 32, 32, 64]))
    return model, tc


def fit(model, tc, steps, data):
    trainer = Trainer(model, data, tc)
    first = [trainer.step()["t_loss"] for _ in range(5)]
    for _ in range(steps):
        out = trainer.step()
    return trainer, np.mean(first), out


def test_late_fusion_learns_distances_and_negatives():
    data = synthetic_episodes(4)
    held = synthetic_episodes(2, seed=7)
    model, tc = setup()
    trainer, first, last = fit(model, tc, 250, data)
    assert last["t_loss"] < 0.6 * first
    assert last["pairs"] > 3000  # every pair of the 64-frame batch, not one per frame
    m = offline_metrics(model, held, np.random.default_rng(0), 600)
    assert m["ordering_acc"] > 0.85, m
    assert m["negative_recall"] > 0.75, m  # without negatives: ~0
    assert m["bin_acc_pm2"] > 0.3, m
    assert m["pose_err_m"] < 1.5, m
    assert trainer.data_share < 0.5


def test_without_negatives_cross_episode_pairs_look_near():
    """The paper's 'only positives' ablation: T never sees other episodes and calls them near."""
    data = synthetic_episodes(4)
    held = synthetic_episodes(2, seed=7)
    with_neg, tc = setup()
    fit(with_neg, tc, 150, data)
    no_neg, tc0 = setup(negative_ratio=0.0)
    fit(no_neg, tc0, 150, data)
    r = np.random.default_rng(0)
    a = offline_metrics(with_neg, held, r, 600)["negative_recall"]
    b = offline_metrics(no_neg, held, np.random.default_rng(0), 600)["negative_recall"]
    assert a > b + 0.3, (a, b)


@pytest.mark.parametrize("fusion", ["late", "early"])
def test_td_variant_and_early_fusion_train(fusion):
    data = synthetic_episodes(3)
    model, tc = setup(fusion, t_learning="td")
    trainer, first, last = fit(model, tc, 150 if fusion == "late" else 80, data)
    assert np.isfinite(last["loss"]) and last["t_loss"] < first
    m = offline_metrics(model, synthetic_episodes(2, seed=3), np.random.default_rng(1), 300)
    assert m["ordering_acc"] > 0.6, m


def test_one_episode_cannot_mine_negatives():
    model, tc = setup()
    with pytest.raises(ValueError, match="at least 2"):
        Trainer(model, synthetic_episodes(1), tc)


def test_view_shift_moves_frames_sideways_and_keeps_them_whole():
    from learner.train import jitter

    img = np.zeros((4, 8, 20, 3), np.uint8)
    img[:, :, 10] = 255  # one bright column
    out = jitter(img, np.random.default_rng(0), 0.0, shift=0.25)
    cols = [int(np.nonzero(o[0, :, 0])[0][0]) for o in out]
    assert out.shape == img.shape and any(c != 10 for c in cols)
    assert all(abs(c - 10) <= 5 for c in cols)  # at most a quarter of the width
    assert jitter(img, np.random.default_rng(0), 0.0) is img  # off: untouched


def test_a_shifted_view_turns_the_pose_label_with_it():
    from learner.pairs import relative_pose
    from learner.train import shift_yaw

    model, tc = setup(view_shift=0.25, camera_hfov=90.0)
    trainer = Trainer(model, synthetic_episodes(2), tc)
    img = np.zeros((6, 36, 48, 3), np.uint8)
    img[:, :, 24] = 255  # one bright column in the middle
    states = np.zeros((6, 3))
    states[:, 0] = np.arange(6)  # driving straight along x
    out, turned = trainer._look(img, states)
    px = np.array([int(np.nonzero(o[0, :, 0])[0][0]) - 24 for o in out])
    assert (px != 0).any() and np.allclose(turned[:, :2], states[:, :2])
    # the picture moved right = the camera turned left (positive yaw), by atan(px / f)
    assert np.allclose(turned[:, 2], shift_yaw(px, 48, 90.0))
    assert np.all(np.sign(turned[:, 2]) == np.sign(px))
    assert np.isclose(shift_yaw(np.array([24]), 48, 90.0)[0], np.pi / 4)  # the image's edge
    # so P's label for a frame ahead now lies to the other side of the turned camera
    rel = relative_pose(turned[:1], states[3:4])[0]
    assert np.sign(rel[1]) == -np.sign(px[0]) or px[0] == 0
    trainer.close()


def test_the_sims_camera_turns_the_way_the_shift_assumes():
    import math

    from agent.robot import SimRobot

    robot = SimRobot("urban", 0, load_config())
    try:
        robot.start_episode(seed=1)
        pose = np.array(robot.ground_truth().pose())
        a = robot.env.world.render_from(pose).astype(float).mean(2)
        b = robot.env.world.render_from(pose + [0, 0, math.radians(5)]).astype(float).mean(2)
        mid = slice(30, a.shape[1] - 30)
        err = {s: np.mean((np.roll(a, s, axis=1)[:, mid] - b[:, mid]) ** 2) for s in range(-12, 13)}
        assert min(err, key=err.get) > 0  # turning left moves the picture right
    finally:
        robot.close()


def _cross_distance(model, data, ea, eb, pairs):
    model.eval()
    with torch.no_grad():
        a = data.images(np.full(len(pairs), ea), np.array([p[0] for p in pairs]))
        b = data.images(np.full(len(pairs), eb), np.array([p[1] for p in pairs]))
        logits, _ = model(a, b)
        return float(model.expected_distance(logits).mean())


def test_mined_anchors_teach_t_that_two_episodes_share_a_place():
    """Episodes 0 and 1 drive one route (the bar is where along it a frame is), in other
    colours. Told nothing, T learns that another colour is far; anchors between the two
    (frame t of one is frame t of the other) teach it the distances across them, and a third
    episode, which drives the route the other way, stays far."""
    data = synthetic_episodes(3)
    rev = data.episodes[2]
    data.episodes[2] = EpisodeFrames(rev.images[::-1].copy(), rev.states, rev.actions)
    anchors = np.array([[0, f, 1, f, 99] for f in range(0, 120, 10)])
    ahead = [(t, t + 5) for t in range(10, 100, 10)]
    plain, tc = setup()
    fit(plain, tc, 200, data)
    model, tc = setup(anchor_batches=0.7)
    trainer = Trainer(model, data, tc, anchors=anchors)
    for _ in range(200):
        out = trainer.step()
    trainer.close()
    assert np.isfinite(out["p_loss"])
    d_max = model.config.d_max
    told = _cross_distance(model, data, 0, 1, ahead)
    untold = _cross_distance(plain, data, 0, 1, ahead)
    assert untold > 0.7 * d_max and told < 0.65 * untold, (told, untold)
    apart = [(t, t + 5) for t in range(0, 40, 5)]  # the bar 60-110 frames apart
    assert _cross_distance(model, data, 0, 2, apart) > 0.7 * d_max


def test_lookalike_pairs_join_each_batch_and_weigh_as_configured():
    data = synthetic_episodes(4)
    model, tc = setup(lookalike_pairs=4, lookalike_share=0.5)
    alike = np.array([[1, 100, 3, 10, 4], [0, 5, 2, 50, 2], [0, 9, 1, 9, 7], [2, 3, 3, 3, 1]])
    trainer = Trainer(model, data, tc, lookalikes=alike)
    batch = trainer._late_batch()
    ep, fr, hard = batch[0], batch[1], batch[6]
    assert len(ep) == tc.batch and hard.shape == (4, 2)
    got = {(int(ep[a]), int(fr[a]), int(ep[b]), int(fr[b])) for a, b in hard}
    assert got == {tuple(r[:4]) for r in alike}
    # each look-alike frame comes with a frame just ahead in its own episode, a positive
    near = np.arange(len(ep) - 8, len(ep))
    assert (ep[near] == ep[hard.ravel()]).all()
    ahead = fr[near] - fr[hard.ravel()]
    assert ((ahead >= 1) | (fr[near] == 119)).all() and (ahead <= 10).all()
    # the 8 ordered look-alike pairs weigh as much as all the other negatives together
    labels, pos, neg, _ = label_all_pairs(ep, fr, model.config.d_max)
    w = pair_weights(labels, pos, neg, tc.negative_ratio, True, model.config.d_max)
    wh = weigh_hard(w, neg, hard, 0.5)
    hm = np.zeros_like(neg)
    hm[hard[:, 0], hard[:, 1]] = hm[hard[:, 1], hard[:, 0]] = True
    hm &= neg
    assert hm.sum() == 8  # all four are pairs of two episodes
    assert np.isclose(wh[hm].sum(), 0.5 * w[neg].sum()) and np.isclose(wh.sum(), w.sum())
    assert np.allclose(wh[pos], w[pos])
    model.train()
    loss, parts = trainer._late_loss(batch)
    assert np.isfinite(loss.item()) and parts["pairs"] == int((pos | neg).sum())
    trainer.close()


def test_val_fraction_0_holds_out_no_episode():
    from learner.data import split

    data = synthetic_episodes(n_eps=5)
    train, held = split(data, 0.2, seed=0)
    assert len(train) == 4 and len(held) == 1 and set(train.ids) | set(held.ids) == set(data.ids)
    train, held = split(data, 0.0, seed=0)  # the navigation graph's every episode trained on
    assert len(train) == 5 and len(held) == 0
    with pytest.raises(ValueError, match="val_fraction"):
        dataclasses.replace(load_config().train, val_fraction=1.0)


def test_a_relabel_hook_decides_each_batch_s_pairs():
    """Trainer(relabel=...) sees every frame batch's labels and what it returns is trained
    on: here only each frame with itself (label 0) is left, so the loss has B pairs."""
    data = synthetic_episodes(3)
    model, tc = setup()
    seen = []

    def only_self(ep, fr, labels, pos, neg, mined):
        seen.append(len(ep))
        eye = np.eye(len(ep), dtype=bool)
        return np.where(eye, 0, labels), eye, np.zeros_like(neg), mined

    trainer = Trainer(model, data, tc, relabel=only_self)
    out = trainer.step()
    trainer.close()
    assert seen == [tc.batch] and out["pairs"] == tc.batch
    early, tce = setup("early")
    with pytest.raises(ValueError, match="late fusion"):
        Trainer(early, data, tce, relabel=only_self)


def test_spot_turns_relabel_a_full_turn_in_each_batch():
    """`train.spot_m`: an episode that turns a full turn on the spot (frames 40-69, 12 deg
    a frame) has its turn's pairs labelled the short way round in the batch T trains on,
    back in time as well; its pairs along the drive keep their temporal labels."""
    data = synthetic_episodes(3)
    st = data.episodes[0].states
    st[40:70, 0] = st[40, 0]
    st[40:70, 2] = np.arange(1, 31) * 2 * np.pi / 30
    st[70:, 0] = st[40, 0] + 0.2 * np.arange(1, 51)
    model, tc = setup(spot_m=0.3)
    seen = []

    def keep(ep, fr, labels, pos, neg, mined):
        seen.append((ep.copy(), fr.copy(), labels.copy(), pos.copy()))
        return labels, pos, neg, mined

    trainer = Trainer(model, data, tc, relabel=keep)
    for _ in range(3):
        trainer.step()
    trainer.close()
    checked = 0
    for ep, fr, labels, pos in seen:
        for a in range(len(ep)):
            for b in range(len(ep)):
                if ep[a] != 0 or ep[b] != 0:
                    continue
                i, j = fr[a], fr[b]
                if 40 <= i < 70 and 40 <= j < 70 and abs(j - i) > 15:
                    short = 30 - abs(j - i)  # frames: the other way round is the shorter
                    assert pos[a, b] and labels[a, b] == short
                    checked += 1
                elif i < 40 and j < 40 and j >= i:
                    assert labels[a, b] == min(j - i, model.config.d_max)
    assert checked > 0


def test_truth_labels_teach_t_that_two_episodes_share_a_place():
    """benchmarks/truth_labels.py's relabel: the synthetic episodes drive one route in other
    colours, so their states are the truth. Told it, T calls frame t of one episode near
    frame t + 5 of another (a plain finetune calls such pairs far:
    test_mined_anchors_teach_t_that_two_episodes_share_a_place), and frames of two
    episodes further apart than d_max steps still far."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parent.parent / "benchmarks" / "truth_labels.py"
    spec = importlib.util.spec_from_file_location("truth_labels", path)
    tl = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tl)
    data = synthetic_episodes(3)
    truth = [e.states.astype(np.float64) for e in data.episodes]
    spm = tl.site_steps_per_metre(truth)
    assert spm == pytest.approx(5.0, rel=0.01)  # 0.2 m a frame
    model, tc = setup()
    d_max = model.config.d_max
    trainer = Trainer(model, data, tc, relabel=tl.truth_relabel(truth, spm, d_max, "positive"))
    for _ in range(200):
        out = trainer.step()
    trainer.close()
    assert np.isfinite(out["p_loss"])
    near = _cross_distance(model, data, 0, 1, [(t, t + 5) for t in range(10, 100, 10)])
    far = _cross_distance(model, data, 0, 1, [(t, t + 50) for t in range(0, 70, 10)])
    assert near < 0.5 * d_max and far > 0.7 * d_max, (near, far)
    # pairs the truth puts at d_max or more stay negatives; `clean` leaves the near ones out
    ep, fr = np.array([0, 0, 1, 1]), np.array([10, 110, 11, 60])
    labels, pos, neg, mined = label_all_pairs(ep, fr, d_max)
    lab, p2, n2, m2 = tl.truth_relabel(truth, spm, d_max, "positive")(
        ep, fr, labels, pos, neg, mined
    )
    assert p2[0, 2] and m2[0, 2] and not n2[0, 2] and lab[0, 2] == 1  # 1 frame on: 0.2 m, 1 step
    assert n2[1, 2] and not p2[1, 2] and lab[1, 2] == d_max  # 99 frames apart: far
    _, p3, n3, _ = tl.truth_relabel(truth, spm, d_max, "clean")(ep, fr, labels, pos, neg, mined)
    assert not p3[0, 2] and not n3[0, 2] and n3[1, 2]
    with pytest.raises(ValueError, match="positive or clean"):
        tl.truth_relabel(truth, spm, d_max, "both")
