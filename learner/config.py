"""The learner's configuration (section `train`): no torch here, so loading a config is cheap."""

from __future__ import annotations

from dataclasses import dataclass

from sim.config import PROJECTIONS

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
    camera_hfov: float  # degrees: a shifted frame is a turned view, and P's label turns with it
    camera_projection: str  # pinhole or fisheye (equidistant): how a column maps to an angle
    t_learning: str  # supervised | td
    # beyond the paper: frames of two episodes with this many agreeing ORB matches (and
    # nearest neighbours in embedding space) are mined as one place, and pairs of the two
    # episodes through it become positives (late fusion; 0: off)
    anchor_matches: int
    anchor_batches: float  # share of frame batches drawn around a mined anchor
    # nearest neighbours whose frames share fewer agreeing matches than this are mined as
    # look-alikes (late fusion; 0: off); each frame batch holds `lookalike_pairs` of them,
    # which carry `lookalike_share` of the negatives' weight (hard negatives)
    lookalike_matches: int
    lookalike_pairs: int
    lookalike_share: float
    max_pairs: int  # late fusion: pairs scored per batch at most (all B^2 when larger)
    val_fraction: float  # share of episodes held out for offline metrics
    eval_pairs: int  # pairs per offline metric
    eval_every: int  # steps between held-out evaluations (0: only at the end)
    seed: int
    threads: int  # torch threads (0: torch's default)
    # beyond the paper (late fusion): pairs of one episode at most this many metres of
    # odometry apart are a turn on the spot, labelled by the turn the short way round
    # (`learner.pairs.spot_turn_labels`; 0: off, the paper's temporal labels)
    spot_m: float = 0.0
    spot_share: float = 0.0  # with spot_m: the positives' weight share such pairs carry

    def __post_init__(self):
        if self.camera_projection not in PROJECTIONS:
            raise ValueError(
                f"camera_projection: '{self.camera_projection}' is not one of "
                f"{', '.join(PROJECTIONS)}"
            )
        if self.t_learning not in T_LEARNING:
            raise ValueError(
                f"t_learning: '{self.t_learning}' is not one of {', '.join(T_LEARNING)}"
            )
        if not 0.0 <= self.negative_ratio < 1.0:
            raise ValueError("negative_ratio must be in [0, 1)")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError("val_fraction must be in [0, 1)")
        if self.spot_m < 0:
            raise ValueError(f"spot_m: {self.spot_m} is negative")
        if not 0.0 <= self.spot_share < 1.0:
            raise ValueError(f"spot_share: {self.spot_share} is not in [0, 1)")
        if not 0.0 <= self.anchor_batches <= 1.0:
            raise ValueError("anchor_batches must be in [0, 1]")
        if self.anchor_matches < 0 or self.lookalike_matches < 0:
            raise ValueError("anchor_matches and lookalike_matches must be 0 (off) or more")
        if not 0.0 <= self.lookalike_share < 1.0:
            raise ValueError("lookalike_share must be in [0, 1)")
        if self.lookalike_pairs < 0 or (
            self.lookalike_matches and 4 * self.lookalike_pairs >= self.batch
        ):
            raise ValueError("lookalike_pairs must be 0 or more, and under a quarter of the batch")


LEARNER_MODES = ("finetune", "target", "source")
SCHEDULING = ("idle", "normal")


@dataclass
class LearnerConfig:
    """The background learner (`ving learner`, started by `ving practice`)."""

    mode: str  # finetune (paper's ViNG-Finetune) | target (from scratch on this place) | source
    check_s: float  # seconds between looks for new experience (APScheduler interval)
    min_new_frames: int  # new frames since the last training that start a finetune
    finetune_steps: int  # gradient steps per finetune
    source_site: str  # a site of the source place's data mixed in ("" : none)
    source_share: float  # share of the training frames drawn from source_site
    promote_margin: float  # a candidate may be this much worse on a metric and still win
    promote_on: list[str]  # offline metrics (held-out episodes of this site) that decide
    rebuild_new_frames: int  # new observations that rebuild the graph with the same model
    fail_penalty: float  # steps added to an edge's weight per failure in practice
    fail_remove: int  # failures after which the edge is left out
    fail_frames: int  # a failure applies to a rebuilt edge whose ends are this close (frames)
    keep_graphs: int  # graph builds kept, newest first (0: all)
    # checkpoints kept, newest first, besides the promoted one and the kept graphs' (0: all)
    keep_checkpoints: int
    threads: int  # torch threads of the learner process
    nice: int  # the learner's niceness: the control loop goes first
    # Linux scheduling class of the learner process: idle (SCHED_IDLE: only CPU time that
    # nothing else wants) | normal (SCHED_OTHER, at `nice`)
    scheduling: str = "normal"

    def __post_init__(self):
        if self.scheduling not in SCHEDULING:
            raise ValueError(
                f"scheduling: '{self.scheduling}' is not one of {', '.join(SCHEDULING)}"
            )
        if self.mode not in LEARNER_MODES:
            raise ValueError(f"mode: '{self.mode}' is not one of {', '.join(LEARNER_MODES)}")
        if not 0.0 <= self.source_share < 1.0:
            raise ValueError("source_share must be in [0, 1)")
