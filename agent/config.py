"""The agent's own configuration sections (the whole config is put together in configs.schema)."""

from __future__ import annotations

from dataclasses import dataclass

LOCALIZATION = ("prior", "filter")
GEOMETRY = ("essential", "compass")
ANCHORS = ("robot", "p", "localized")
UNMATCHED_ANCHORS = ("waypoint", "p", "odometry")
TRAIL_BY = ("t", "features")
UNMATCHED = ("best", "hold", "driven", "verified")
VERIFY_BY = ("t", "cosine")  # nav.verify_by
LOOK_FOR = ("match", "route")  # nav.look_for
PLAN_FROM = ("joined", "o_t")  # nav.plan_from


@dataclass
class CollectConfig:
    episode_minutes: float  # longest episode; longer collections are split into several
    route_min: float  # m, shortest route the scripted teleoperator drives
    route_max: float  # m, longest
    weave: (
        float  # m: the scripted teleoperator swings this far to either side of its route (0: none)
    )
    drive_back: float = 0.0  # share of finished routes the scripted teleoperator drives back
    # beyond the paper: after driving this many metres the scripted teleoperator turns a full
    # turn on the spot (0: never), so the graph can turn a route round there
    spin_every: float = 20.0
    # beyond the paper, sim only: every this many seconds of robot time the light and season
    # are drawn anew within the episode (0: an outing's light, as a real one has). For source
    # data: T's near pairs then span light, so it learns the place and not the hour.
    relight_s: float = 0.0
    # sim: each episode of a collection after the first starts where the last one stopped
    # (one drive cut into episodes, as a real robot's is), its index row saying so
    # (`continues`, and where it starts by the last one's odometry); false: each starts at
    # a random free pose
    continuous: bool = False

    def __post_init__(self):
        if self.relight_s < 0:
            raise ValueError(f"relight_s: {self.relight_s} is below 0 (0: off)")
        if self.spin_every < 0:
            raise ValueError(f"spin_every: {self.spin_every} is below 0 (0: off)")


@dataclass
class NavConfig:
    connect: int  # o_t and o_G get edges to this many most-traversable nodes
    candidates: int  # nearest nodes in embedding space scored in a global localization
    local_radius: float  # steps along the graph around the last localized node tried first
    local_threshold: float  # steps: a local match this good skips the global search
    relocalize_after: int  # steps in a row without a good local match before a global search
    goal_cutoff: float  # steps: a node further than this from o_G is not joined to it
    join_margin: float  # steps: o_t and o_G join only nodes within this of their best match
    join_radius: float  # steps along the graph: o_G joins only nodes this near its best match
    waypoint_min: float  # steps: the waypoint is the first path node at least this far
    lookahead: int  # path nodes examined for it
    skip_passed: bool  # and not one the robot has passed (T nearer from it than to it)
    reach_threshold: float  # steps: T(o_t, o_G) under this counts towards "reached"
    reach_steps: int  # consecutive steps under reach_threshold to declare the goal reached
    reach_matches: int  # with geometry: or this many agreeing features with the goal image (0: off)
    reach_plan: float  # steps: ... where T(o_t, o_G) < goal_cutoff or the plan's cost is under this
    reach_window: int  # steps: T's near needs the goal's features on one of the last this many
    reach_joined: float  # steps: with those features, the plan's cost under this counts as near
    timeout_s: float  # give up after this much robot time
    stuck_s: float  # give up when the plan's cost to the goal has not come down for this long
    # beyond the paper: after this long without progress (less than stuck_s), the nodes
    # the robot has been aiming at cost `stall_penalty` steps more to reach, o_t is
    # localized afresh, and the trip goes on; at most `stall_max` times a trip (0 s: off)
    stall_s: float
    stall_penalty: float
    stall_max: int
    max_collisions: int  # give up after this many bumps
    kp: float  # PD gains on the heading error (rad -> rad/s)
    kd: float
    k_linear: float  # forward speed per metre to the waypoint (1/s)
    smoothing: float  # share of the previous waypoint target kept (odometry frame)
    watchdog_s: float  # a robot gets stop() if no command arrives for this long
    backoff_s: float  # after a bump, reverse for this long before replanning
    bump_turn: float  # rad: then turn this far in place, left and right on alternate bumps
    collision_penalty: float  # steps added to the edge the robot bumped on (0: none)
    bump_memory_m: float  # m: a forward command this near a remembered bump turns away (0: off)
    bump_clearance: float  # m: ... where the bump lies within this of the robot's axis
    geometry: bool  # bearing to the waypoint from two-view geometry where features match
    geometry_features: int  # ORB features per image
    geometry_min_inliers: int  # RANSAC inliers (compass: agreeing matches) needed, else P alone
    geometry_method: str  # essential (two-view pose) | compass (turn from the features' shift)
    # with geometry: where the route to the waypoint follows one episode's edges, steer by
    # that episode's odometry from the route's first node, which stands where
    # `odometry_anchor` says: robot (at the robot, turned as the features say) | p (at P's
    # distance, the features' way) | localized (o_t's node at the robot, turned as the
    # features say, and the route's first node where the episode drove from there)
    odometry_edges: bool
    verify: int  # o_G's and a trip's first localization: T's best re-ranked by features (0: off)
    # rad/s: with geometry, turn in place to find an unmatched waypoint's view (0: off)
    search_turn: float
    search_after: int  # steps without a feature match to the waypoint before that search
    # rad: turning in place (search turns, turn edges) allowed before the robot has to drive
    # `spin_reset` metres (by odometry) from where it last turned in place (0: no limit)
    spin_max: float
    spin_reset: float
    # with stored node features: a global relocalization mid-trip moves o_t only to a node
    # whose frame shares this many agreeing features with the view (0: T's best)
    relocalize_matches: int
    # and a trip whose first localization those features did not verify looks globally
    # on its first `relocalize_after` steps until one does
    recheck_start: bool
    localization: str  # prior (the paper's, with a temporal prior) | filter (a belief over nodes)
    filter_move: float  # filter: most of a node's belief that moves along its edges per step
    filter_floor: float  # filter: likelihood of a node T says is not near o_t
    filter_scale: float  # filter: T's distance d weighs a node by floor + exp(-d / scale)
    filter_support: int  # filter: most-believed nodes scored by T each step (plus the global ones)
    # beyond the paper: a turn on the spot goes on the way it started, up to a full turn
    turn_commit: bool = True
    # beyond the paper, rad: a turn on the spot of more than this (near a half turn, where
    # either way is as short) goes the way the robot already turns, and a turn edge's
    # turn goes on while its far node stays the plan's (0: off)
    turn_hold: float = 0.0
    # beyond the paper, with geometry: a local step moves o_t off its episode's own edges
    # (across a merge or a shortcut) only where that node's frame shares this many agreeing
    # features with the view (0: T decides)
    cross_matches: int = 0
    # m/s: where the plan goes back along one episode, back up along it (0: off)
    reverse_speed: float = 0.0
    # beyond the paper, with geometry: where the plan's cost is under this (steps: o_t at
    # a node the goal joins), `reach_close_matches` agreeing features with the goal image
    # count towards "reached" (0: off)
    reach_close: float = 0.0
    reach_close_matches: int = 40
    # beyond the paper: mid-trip, no global relocalization while the robot's odometry says
    # it drove less than this (m) over the last `relocalize_after` steps: turning on the
    # spot, it is where it was (0: off)
    still_m: float = 0.0
    # beyond the paper, with geometry: mid-trip, a verified global relocalization to a
    # node away from o_t's moves o_t there only after this many verified searches in a
    # row agree (each lands among the nodes around the one before; 1: the first one does)
    relocalize_agree: int = 1
    # beyond the paper: ... and only where T matches the view from this many control
    # steps back to a node near the new one at least as well as to one near o_t's (0: off)
    relocalize_trail: int = 0
    # ... judged by T's best match for that view (t), or, with geometry, by the most
    # agreeing ORB features between it and T's `verify` best nodes on each side (features)
    trail_by: str = "t"
    # where no node around o_t's matches the view under `local_threshold` (and no global
    # search moves it), o_t goes to: best (T's best of those poor matches) | hold (beyond
    # the paper: stays on its node) | driven (beyond the paper: T's best of the nodes along
    # the last matched node's episode that lie as far from it, by that episode's odometry,
    # as the robot has driven since, by its own) | verified (beyond the paper: whichever of
    # T's `verify` best of them shares the most agreeing features with the view; stays on
    # its node where none does)
    unmatched: str = "best"
    # beyond the paper, with geometry: the most feature matches (view against a node's
    # frame) one step's localization makes; a search whose candidates would exceed it asks
    # only nodes already matched with the view (0: no limit)
    match_budget: int = 0
    # beyond the paper, with geometry: which of a search's candidates are verified: the
    # `verify` that T puts nearest (t), or the `verify` whose embeddings are nearest the
    # view's by cosine (cosine: how alike they look, not how far T says they are to drive)
    verify_by: str = "t"
    # beyond the paper, with geometry: the goal image joins, beside T's matches, the
    # candidates (`candidates` nearest by embedding) whose frames share this many agreeing
    # features with it, whatever T says (0: off). T trained on one outing can call the
    # same place at another hour far (up to d_max); its features still match
    goal_matches: int = 0
    odometry_anchor: str = "p"
    # m, with odometry_edges: the waypoint pushed on along one episode's odometry to at
    # least this far from the route's first node (0: T's waypoint), and no further than
    # where that odometry has turned `carrot_turn` rad
    carrot_m: float = 0.0
    carrot_turn: float = 0.6
    # with odometry_edges: where the route's first node's frame matches no feature, that
    # node placed by `p` (P's turn at the robot, or P's pose with `odometry_anchor: p`) or
    # by `odometry` (the last node whose frame matched, where the robot's odometry has
    # carried it since, and the route's first node where that node's episode drove from
    # it; else P), and the waypoint by the episode's odometry from there, instead of P
    # asked about the waypoint itself (which, behind the robot, it puts ahead: P never saw
    # a pair back in time). waypoint: P about the waypoint (the paper)
    anchor_unmatched: str = "waypoint"
    # beyond the paper, with geometry: a trip whose first view's best verified match shares
    # fewer than `look_matches` agreeing features with it first looks around, turning on the
    # spot through `look_around` stops of a full turn (ending early at a view that shares
    # `look_enough`), and sets out facing the view that matched best (0: off)
    look_around: int = 0
    look_matches: int = 20
    look_enough: int = 60
    look_share: float = 0.25  # the most of a trip's time (`timeout_s`) a look may take
    # what a look faces: the view that matched best (match), or, with the goal set, of the
    # views whose match shares `look_matches` agreeing features, the one whose plan to the
    # goal is cheapest (route: every trip looks, through all its stops)
    look_for: str = "match"
    # beyond the paper, rad: while the waypoint is more than this off the robot's heading
    # (turning to face it, mostly on the spot), the controller keeps the target it turns
    # to in the odometry frame, for at most the time of a full turn, whatever the next
    # steps' plans say (0: off, each step's waypoint at once)
    face_hold: float = 0.0
    # beyond the paper: at a place the graph turns at (o_t's node has turn edges), the way
    # out is chosen once for the place (its nodes' distances to the goal, over an edge that
    # leaves it ahead), the robot turns to it by odometry and drives out along it for up
    # to 1.5 m or 8 s, whatever o_t does meanwhile (false: each step's plan)
    place_exit: bool = False
    # beyond the paper: o_t is looked for first among the last step's plan (its first this
    # many nodes within `local_radius` steps, and the nodes o_t stood on the last few
    # steps), and off it only after `relocalize_after` steps in a row without a match
    # there under `local_threshold` (0: off, the temporal prior's whole neighbourhood)
    follow_route: int = 0
    # beyond the paper, m: a waypoint this near the robot (a turn edge's far node) is faced
    # on the spot, turned to the heading its frame was taken at (0: its bearing, as any)
    face_near: float = 0.0
    # beyond the paper, with geometry: a plan starting with a turn on the spot whose far
    # node's frame shares this many agreeing features with the view (and faces the way
    # the robot does, by the compass) starts from that node: the turn is done (0: off)
    turn_seen: int = 0
    # beyond the paper, with geometry and odometry_edges: a plan starting with an edge
    # across episodes (a verified link, a shortcut: no odometry) whose far node's frame
    # shares this many agreeing features with the view starts from that node, so that
    # the waypoint is placed along its episode's odometry from it (0: off)
    cross_seen: int = 0
    # beyond the paper, m, with geometry and `odometry_edges`: where the plan, from a first
    # node whose frame the view matches, goes back along one episode (each next node behind
    # by its odometry) for at least this far, the robot turns round and drives that whole
    # stretch by the episode's odometry, committed, before it plans again (0: off)
    back_leg: float = 0.0
    # ... counting a verified link or a shortcut between two nodes of one episode as part
    # of that stretch, placed by the episode's odometry along its edges (false: along
    # edges only)
    back_links: bool = False
    # beyond the paper, with geometry: a poor local match (nothing around o_t's node under
    # `local_threshold`) whose node (`unmatched`'s pick) shares this many agreeing features
    # with the view counts as matched: no global search follows it (0: off)
    local_matches: int = 0
    # beyond the paper, m: the motion gate. Where o_t's node (or the route's first) shares
    # `gate_anchor` agreeing features with the view, the robot is placed there; from then
    # on, a local candidate of that node's episode (its edges with odometry) whose pose by
    # that odometry lies more than this plus a tenth of the way driven from where the
    # wheel odometry puts the robot costs `gate_weight` steps a metre more, and a node
    # the episode's odometry does not reach `gate_other` steps (0: off)
    motion_gate: float = 0.0
    gate_anchor: int = 40
    gate_weight: float = 5.0
    gate_other: float = 4.0
    gate_m: float = 15.0  # ... until the robot has driven this far from the anchor
    gate_global: bool = False  # ... and a mid-trip global search goes nowhere it penalises
    # beyond the paper: the plan starts at o_t's node (o_t), or at whichever of T's
    # `connect` best nodes is cheapest to the goal counting T's distance to it (joined, the
    # paper's: o_t joins the graph by its most-traversable nodes)
    plan_from: str = "joined"
    # beyond the paper, steps: a node off the last step's plan (and off the nodes o_t stood
    # on lately) is taken for o_t, and the plan started from it, only where T puts it this
    # much nearer than the best node on the plan (0: off)
    route_margin: float = 0.0
    # beyond the paper, steps: an edge between two episodes' nodes (a merge along, a
    # shortcut) costs this many more in the plan, so that routes change episode only where
    # it saves that much (0: off, T's weights)
    across_steps: float = 0.0
    # o_t joins the graph for the plan's start by this many of its most-traversable nodes
    # (0: `connect`, as o_G does)
    start_connect: int = 0
    # beyond the paper, m: the plan's start candidates along o_t's node's episode are weighed
    # by that episode's odometry from where the robot stands (at o_t's node, turned as the
    # compass says): steps to turn to, drive to and turn to each, not T's guess; the
    # episode's nodes within this many metres join them (0: off, T's distances)
    start_odometry: float = 0.0

    def __post_init__(self):
        if self.across_steps < 0:
            raise ValueError(f"across_steps: {self.across_steps} is below 0 (0: off)")
        if self.geometry_method not in GEOMETRY:
            raise ValueError(
                f"geometry_method: '{self.geometry_method}' is not one of {', '.join(GEOMETRY)}"
            )
        if self.odometry_anchor not in ANCHORS:
            raise ValueError(
                f"odometry_anchor: '{self.odometry_anchor}' is not one of {', '.join(ANCHORS)}"
            )
        if self.anchor_unmatched not in UNMATCHED_ANCHORS:
            raise ValueError(
                f"anchor_unmatched: '{self.anchor_unmatched}' is not one of "
                f"{', '.join(UNMATCHED_ANCHORS)}"
            )
        if self.localization not in LOCALIZATION:
            raise ValueError(
                f"localization: '{self.localization}' is not one of {', '.join(LOCALIZATION)}"
            )
        if self.trail_by not in TRAIL_BY:
            raise ValueError(f"trail_by: '{self.trail_by}' is not one of {', '.join(TRAIL_BY)}")
        if self.match_budget < 0:
            raise ValueError(f"match_budget: {self.match_budget} is below 0 (0: no limit)")
        if self.goal_matches < 0:
            raise ValueError(f"goal_matches: {self.goal_matches} is below 0 (0: off)")
        if self.verify_by not in VERIFY_BY:
            raise ValueError(f"verify_by: '{self.verify_by}' is not one of {', '.join(VERIFY_BY)}")
        if self.unmatched not in UNMATCHED:
            raise ValueError(f"unmatched: '{self.unmatched}' is not one of {', '.join(UNMATCHED)}")
        if self.face_hold < 0:
            raise ValueError(f"face_hold: {self.face_hold} is below 0 (0: off)")
        if self.reach_window < 1:
            raise ValueError(f"reach_window: {self.reach_window} is below 1 (1: this step's)")
        if self.reach_joined < 0:
            raise ValueError(f"reach_joined: {self.reach_joined} is below 0 (0: off)")
        if self.reach_close < 0:
            raise ValueError(f"reach_close: {self.reach_close} is below 0 (0: off)")
        if self.reach_close_matches < 1:
            raise ValueError(f"reach_close_matches: {self.reach_close_matches} is below 1")
        if self.look_for not in LOOK_FOR:
            raise ValueError(f"look_for: '{self.look_for}' is not one of {', '.join(LOOK_FOR)}")
        if self.plan_from not in PLAN_FROM:
            raise ValueError(f"plan_from: '{self.plan_from}' is not one of {', '.join(PLAN_FROM)}")


TRIAL_SEASONS = ("drawn", "explored")  # eval.season


@dataclass
class EvalConfig:
    explore_minutes: float  # teleop exploration of each eval seed (the place's prior data)
    finetune_steps: int  # training steps on that data, from the shipped source model
    policy_steps: int  # behaviour-cloning steps for "direct actions"
    radius: float  # m: success needs the robot this close to the goal
    tolerance: float  # start-goal shortest-path distance within d * (1 +- tolerance)
    arrival_deg: float  # the goal's view faces within this of the way the path arrives (180: any)
    timeout_base_s: float  # robot time allowed per trial: base + per metre of expert path
    timeout_per_m_s: float
    gen_chunk_minutes: float  # --generalization: practice between two synchronous learner runs
    season: str = "drawn"  # trials' season: drawn (each its own) | explored (the exploration's)
    # h: >0, each trial's hour within this of the exploration's (0: drawn over the day)
    hour_window: float = 0.0
    # >0: only trips whose expert path the exploration saw the right way round for this share
    way_seen: float = 0.0

    def __post_init__(self):
        if self.season not in TRIAL_SEASONS:
            raise ValueError(f"season: '{self.season}' is not one of {', '.join(TRIAL_SEASONS)}")
        if not 0.0 <= self.way_seen <= 1.0:
            raise ValueError(f"way_seen: {self.way_seen} is not a share between 0 and 1")
        if self.hour_window < 0:
            raise ValueError(f"hour_window: {self.hour_window} is negative")


@dataclass
class MissionConfig:
    misfire_grace_s: float  # a run missed by more than this is not run late, it is missed
    timezone: str  # the zone mission times are written in
    thumb_width: int  # px, thumbnails in reports
    change_threshold: float  # discrepancy above the goal's previous runs that reports a change


@dataclass
class EarthRoverSettings:
    sdk_url: str  # the Frodobots SDK server (LeRobot 0.6.1 ignores its own sdk_url: set here)
    max_linear: float  # m/s the rover makes at command 1.0 (calibrate: drive 1.0 for 5 s)
    max_angular: float  # rad/s at command 1.0 (calibrate: spin 1.0 for one turn)
    angular_sign: float  # 1 if a positive command turns left (counter-clockwise), else -1
    wheel_diameter: float  # m, for odometry from wheel RPMs


@dataclass
class LeKiwiSettings:
    remote_ip: str  # the LeKiwi host (Raspberry Pi) running lerobot.robots.lekiwi.lekiwi_host
    max_linear: float  # m/s, ving clips x.vel to this
    max_angular: float  # rad/s, ving clips theta.vel to this (sent in deg/s)


@dataclass
class RobotsConfig:
    rate_hz: float  # control rate on a real robot (the sim's is sim.robot.control_hz)
    link_timeout_s: float  # no fresh telemetry for this long: link lost, stop
    stale_frame_s: float  # the same camera frame for this long: stale camera, stop
    earthrover: EarthRoverSettings
    lekiwi: LeKiwiSettings


GOAL_STRATEGIES = ("uniform", "curriculum", "weak")


@dataclass
class PracticeConfig:
    """Self-practice (`ving practice`): exploration first, then self-goals."""

    explore_minutes: float  # teleop exploration when the site holds less than this
    goal_strategy: list[str]  # uniform (paper) and, combinable, curriculum and weak
    min_steps: float  # a self-goal at least this far along the graph (steps)
    curriculum_start: float  # steps: the first goals are at most this far
    curriculum_max: float  # steps: the band grows up to this
    curriculum_growth: float  # the band is multiplied by this after a good run ...
    curriculum_up: float  # ... of rolling success at least this
    curriculum_down: float  # rolling success at most this narrows it again
    rolling: int  # trips in the rolling success
    weak_power: float  # weak: weight = (1 + fails) / (1 + visits) ** power
    swap_check: bool  # pick up the newest graph and model at each episode boundary
    learner_restarts: int  # a learner that dies is restarted this many times
    max_speed: float  # sim: robot seconds per wall second at most (0: as fast as it goes);
    # the learner trains in wall time, so an unthrottled sim outruns it
    min_reachable: float = 0.0  # beyond the paper: no self-goal from a start whose graph
    # reaches less than this share of the nodes (a corner with no way out); drive about instead
    adapt_first: bool = False  # beyond the paper: before the first self-goal, one finetune
    # on what the site holds (the exploration) and a graph built with it, if promoted
