"""The learner's configuration (section `train`): no torch here, so loading a config is cheap."""

from __future__ import annotations

from dataclasses import dataclass

T_LEARNING = ("supervised", "td")


@dataclass
class TrainConfig:
    lr: float  # Adam learning rate (paper 1e-4)
    batch: int  # frames per batch (late fusion) or pairs per batch (early); paper 128
    episodes_per_batch: int  # late fusion: episodes a frame batch is drawn from
    span: int  # late fusion: frames window drawn from in each episode
    negative_ratio: float  # share of T's loss on negatives; 0 = "only positives" ablation
    balance_bins: bool  # equal loss share per distance bin among positives
    pose_weight: float  # weight of P's L2 loss
    pose_range: int  # P learns on positives at most this many steps apart (waypoints are near)
    augment: float  # strength of per-frame lighting jitter (0: none)
    view_shift: float  # per-frame random horizontal shift, share of the width (0: none)
    t_learning: str  # supervised | td
    max_pairs: int  # late fusion: pairs scored per batch at most (all B^2 when larger)
    val_fraction: float  # share of episodes held out for offline metrics
    eval_pairs: int  # pairs per offline metric
    eval_every: int  # steps between held-out evaluations (0: only at the end)
    seed: int
    threads: int  # torch threads (0: torch's default)

    def __post_init__(self):
        if self.t_learning not in T_LEARNING:
            raise ValueError(
                f"t_learning: '{self.t_learning}' is not one of {', '.join(T_LEARNING)}"
            )
        if not 0.0 <= self.negative_ratio < 1.0:
            raise ValueError("negative_ratio must be in [0, 1)")
