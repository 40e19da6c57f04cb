# ving defaults. One section per component; `--config FILE` merges a file of the same shape on
# top, and a key that no component knows is refused with its dotted path.

sim:
  robot:                     # Clearpath Jackal-like differential drive (paper IV-A)
    max_linear: 1.0          # m/s
    max_angular: 1.5         # rad/s
    max_linear_accel: 2.0    # m/s^2
    max_angular_accel: 4.0   # rad/s^2
    wheel_base: 0.43         # m
    length: 0.51             # m
    width: 0.43              # m
    height: 0.25             # m
    mass: 17.0               # kg
    control_hz: 5.0          # commands per second
    physics_timestep: 0.008  # s (25 MuJoCo steps per control step)
    grass_drag: 0.8          # speed kept while pushing through tall grass
  camera:
    width: 160               # pixels (paper: 160x120 RGB)
    height: 120
    fovy: 90.0               # degrees vertical, ~106 degrees horizontal at 4:3
    mount_height: 0.45       # m
    mount_forward: 0.2       # m
    projection: pinhole      # or fisheye: the paper's 170-degree lens, composed of 3 renders (sim/camera.py)
    fisheye_hfov: 170.0      # degrees across the width, fisheye only
  odometry:
    wheel_gain_std: 0.01     # per-episode encoder scale error, per wheel
    wheel_base_error_std: 0.02
    speed_noise_std: 0.03    # per-step, fraction of wheel speed
    speed_noise_floor: 0.003 # m/s
    slip_spin: 0.5           # wheels spin at this share of the speed they could not make
  conditions:
    hours: [7.0, 19.0]       # time of day, drawn per episode
    seasons: [spring, summer, autumn, winter]
  render:
    shadows: false           # shadows cost ~2x frame time on llvmpipe
    fog: true
    visibility: 90.0         # m, fog is complete here
    numslices: 12
    numstacks: 6
  map_resolution: 0.2        # m, ground-truth free-space grid
  clearance: 0.35            # m, obstacle inflation for the scripted driver's planner

place: {}                    # overrides of configs/places/<place>.yaml, e.g. {size: 20}

memory:
  vcodec: libsvtav1          # LeRobot's default camera codec (AV1)
  crf: 30
  keep_versions: 3           # older dataset versions kept for readers that opened them

collect:
  episode_minutes: 2.0       # longer collections are split into episodes of this length
  route_min: 8.0             # m, the scripted teleoperator's routes
  route_max: 45.0
  weave: 0.0                 # m: swing this far to either side of the route and back (0: drive the route)
  drive_back: 0.0            # share of finished routes then driven back the way they came (0: none)
  spin_every: 20.0           # beyond the paper, m: after driving this far, turn a full turn on the spot, so the graph can turn a route round there (0: never; with nav.turn_commit, as many goals and twice the path completed, see benchmarks/NAVIGATION.md)
  continuous: false          # sim: each episode of a collection starts where the last one stopped (one drive cut into episodes, as a real robot's is; false: a random free pose each; measured: 18 goals of 85 against 21, see benchmarks/NAVIGATION.md)
  relight_s: 0.0             # sim, source data only: draw the light and season anew every this many seconds within an episode (0: an outing's light)

# T and P, the paper's configuration (IV-E). configs/cpu.yaml is the CPU profile laid over it.
model:
  encoder: paper             # MobileNetV2 features -> 1024-d latent
  fusion: early              # the image pair stacked as 6 channels
  width: 160
  height: 120
  latent: 1024
  hidden: 256                # each head: three dense layers
  d_max: 50                  # distance bins 0..d_max; d_max = negatives / not traversable
  channels: [32, 64, 128, 256]   # compact encoder only

train:
  lr: 1.0e-4                 # Adam (paper)
  batch: 128                 # paper
  episodes_per_batch: 4      # late fusion: a frame batch comes from this many episodes
  span: 100                  # late fusion: window of frames per episode (2 d_max)
  negative_ratio: 0.5        # share of T's loss on cross-episode negatives; 0 = only positives
  balance_bins: true
  pose_weight: 0.1           # P's squared metres are ~10x T's cross-entropy: keep T in charge of the encoder
  pose_range: 25             # P is asked about the next waypoint only: learn it up to 5 s ahead
  augment: 1.0               # per-frame lighting jitter, so T looks at places, not at the light
  view_shift: 0.0            # per-frame random horizontal shift (share of the width); see the README
  camera_hfov: 106.0         # degrees, the camera's horizontal field of view (sim: 90 vertical at 4:3)
  camera_projection: pinhole # or fisheye (equidistant, as sim.camera.projection: fisheye)
  t_learning: supervised     # or td
  anchor_matches: 0          # beyond the paper: mine places two episodes share (agreeing ORB matches); 0 off
  anchor_batches: 0.5        # share of frame batches drawn around a mined place
  lookalike_matches: 0       # beyond the paper: mine views T confuses (fewer agreeing matches); 0 off
  lookalike_pairs: 16        # mined look-alike pairs in each frame batch (their 32 frames and a next frame each)
  lookalike_share: 0.5       # share of the negatives' weight the look-alike pairs carry
  spot_m: 0.0                # beyond the paper, m: pairs of one episode at most this far apart by odometry are a turn on the spot, labelled by the turn the short way round (0: off, the paper's temporal labels; at 0.3, 41 goals of the town's 120 against 47, see benchmarks/NAVIGATION.md)
  spot_share: 0.0            # ... and those pairs carry this share of the positives' weight (0: as drawn, a few in a batch)
  max_pairs: 16384           # late fusion: all 128 x 128 ordered pairs
  val_fraction: 0.2          # episodes held out for the offline metrics (0: none, metrics on training episodes; trained on all the dev site's 20 min: 43 goals of the town's 120 against 47, see benchmarks/NAVIGATION.md)
  eval_pairs: 1500
  eval_every: 0
  seed: 0
  threads: 0

graph:                       # the topological graph (paper IV-B)
  sparsify_threshold: 6.0    # steps: an observation a kept node reaches faster than this is redundant
  edge_cutoff: 20.0          # steps: edges T puts beyond this are not traversable and not kept
  cross_edge_cutoff: 10.0    # steps: a shortcut (an edge not along one episode) must be this short both ways ...
  sequence_check: 2          # ... and its ends' neighbouring nodes along their episodes must match (0: off)
  temporal_window: 4         # kept neighbours along an episode scored as edge candidates
  neighbours: 10             # nearest neighbours in embedding space scored as edge candidates
  dense: false               # true: the "no pruning" ablation
  dense_stride: 5            # a dense graph keeps every n-th frame
  verify_matches: 40         # with nav.geometry, beyond the paper: a shortcut T doubts is kept where the frames share 40 agreeing ORB matches (0: off) ...
  merge_matches: 0           # ... merging an observation into another episode's node needs this many too (0: T and the sequence check decide; verified, look-alikes came back as shortcuts) ...
  shortcut_matches: 0        # ... and so does a shortcut T accepts (0: T decides; verified, 47% of node pairs 5-40 m apart lost their path, see the README)
  turn_radius: 1.5           # beyond the paper: two nodes of one episode this near (m, by its wheel odometry) facing > 60 deg apart are joined: the robot turns on the spot (0: off) ...
  turn_steps: 10.0           # ... at 10 steps a half turn, plus the distance at the episode's steps per metre (measured at 40: half the plans starting with a turn, 39 goals of 160 against 41) ...
  turn_path: 30.0            # ... where the episode drove at most 30 m between them (odometry drifts: at 80 m, 1.6% of these edges joined places > 10 m apart)
  keep_driven: false         # beyond the paper: a step an episode drove between two kept observations in fewer than edge_cutoff frames is kept (at edge_cutoff steps) where T cuts it (false: T decides; measured, see benchmarks/NAVIGATION.md)
  back_steps: 0.0            # beyond the paper: an edge against its episode's drive weighs T's distance the way the episode drove plus this many steps (20: two half turns; 0: T's own guess back in time, which it was never trained on; measured at 20: 37 goals of 160 against 41, see benchmarks/NAVIGATION.md)
  back_fill: 0.0             # beyond the paper, steps: an along edge between two strongly connected parts, kept one way only, gets its way back at its weight plus this many (the turns round): no part of the graph is a dead end (0: off; measured at 20: 45 goals of the town's 120 against 47, 18 of the park's 90 against 19, the routes it adds going back along streets driven one way, see benchmarks/NAVIGATION.md)
  chain_episodes: true       # episodes that go on where the last one stopped (`ving record`'s on a real robot, collect.continuous in the sim) are one drive to the graph: along edges, their odometry and turns run across the cut (measured: 18 goals of 85 against 17 on the same continuous sites, see benchmarks/NAVIGATION.md)
  trips: reached             # beyond the paper: the robot's own trips (practice, patrol, delivery, navigate) in the graph: all | reached (those that reached their goal) | none; exploration always, and finetuning learns from every episode (measured, see benchmarks/NAVIGATION.md)

nav:                         # reaching a goal image (paper Alg. 2)
  connect: 5                 # o_t and o_G join the graph by their 5 most-traversable nodes
  candidates: 48             # nearest nodes (embedding space) scored when localizing globally
  local_radius: 15.0         # the temporal prior: nodes within 15 steps (graph) of the last localization (8: 8 goals of 25 against 11, see benchmarks/NAVIGATION.md)
  local_threshold: 8.0       # steps: a local match this good skips the global search ...
  relocalize_after: 5        # ... and only after 5 steps in a row without one, a global search
  goal_cutoff: 25.0          # steps: nodes further than this from the goal are not joined to it
  join_margin: 6.0           # steps: o_t and o_G join only nodes within this of their best match
  join_radius: 30.0          # steps along the graph: o_G joins only nodes this near its best match (a look-alike elsewhere is far)
  waypoint_min: 5.0          # steps: the waypoint is the first node on the path this far from o_t
  lookahead: 8               # path nodes examined for it
  skip_passed: true          # beyond the paper: never a node already passed (T puts it nearer to o_t than o_t to it)
  reach_threshold: 5.0       # steps: T(o_t, o_G) below this ...
  reach_steps: 3             # ... for 3 steps in a row: goal reached
  reach_matches: 60          # with geometry, beyond the paper: or 60 agreeing ORB matches with the goal image, where T(o_t, o_G) < goal_cutoff or the plan's cost < reach_plan; and T's "reached" needs geometry_min_inliers of them (0: T alone)
  reach_plan: 40.0           # steps
  reach_window: 10           # beyond the paper, steps: those geometry_min_inliers features on this step or one of the 9 before (1: this step's) ...
  reach_joined: 3.0          # ... and with them, the plan's cost under 3 steps counts as T's near (o_t at a node the goal joins; 0: off; both measured, see benchmarks/NAVIGATION.md)
  reach_close: 6.0           # beyond the paper, with geometry, steps: where the plan's cost is under this (o_t at a node the goal joins), reach_close_matches agreeing features with the goal image count towards "reached" too (0: off; 49 goals of the town's 120 against 47; replayed on 567 traced trials 7 more within 3 m, and no trip that had reached its goal ended further off, see benchmarks/NAVIGATION.md) ...
  reach_close_matches: 40    # ... (fewer than reach_matches: the plan puts the robot at the goal)
  timeout_s: 240.0           # robot time
  stuck_s: 40.0              # the plan's cost to the goal not down for this long: stuck
  stall_s: 10.0              # beyond the paper: not down for 10 s, the nodes aimed at since are dearer to reach ...
  stall_penalty: 20.0        # ... by 20 steps, o_t is localized afresh, and the trip goes on ...
  stall_max: 5               # ... at most 5 times a trip, then stuck_s applies (0 s: off; measured, see benchmarks/NAVIGATION.md)
  max_collisions: 12
  kp: 1.2                    # PD on the heading error
  kd: 0.15
  k_linear: 0.8              # forward speed per metre to the waypoint
  smoothing: 0.5             # share of the previous waypoint target kept, in the odometry frame
  face_hold: 0.0             # beyond the paper, rad: while the target is more than this off the robot's heading, it is kept (odometry frame) for up to a full turn's time, whatever the plan then says (0: off; measured at 1.0: 17 goals of 85 against 21, more time at one spot, see benchmarks/NAVIGATION.md)
  watchdog_s: 1.0            # stop() when no command came for this long
  backoff_s: 1.0             # after a bump, reverse for 1 s ...
  bump_turn: 0.8             # ... turn 0.8 rad in place, left and right on alternate bumps (0: not at all) ...
  collision_penalty: 20.0    # ... and replan: the edge it bumped on is now 20 steps dearer
  bump_memory_m: 1.0         # beyond the paper, m: the bumps' places are remembered (odometry) for the trip, and a forward command that would drive within this of one, ahead ...
  bump_clearance: 0.35       # ... and within this of the robot's axis, turns away from it first, slower the nearer (0 m: off; measured: as many goals, half the time in contact, see benchmarks/NAVIGATION.md)
  geometry: true             # beyond the paper: the waypoint's bearing from the images (OpenCV), P's distance kept ...
  geometry_method: compass   # ... compass: the turn from the matched ORB features' sideways shift; essential: the two-view pose ...
  geometry_features: 400     # ... ORB features per image (a 160x120 frame has 250-400 corners; matching 800 x 800 cost 3 ms a step) ...
  geometry_min_inliers: 10   # ... where this many matches agree (compass; 30 RANSAC inliers suit essential), else P alone
  odometry_edges: true       # ... where the route to the waypoint is one episode's edges, the waypoint is where that episode's odometry puts it from the route's first node (teach and repeat) ...
  odometry_anchor: robot     # ... that node standing where the robot is, turned as the features say (p: at P's distance, the features' way; localized: o_t's node standing there, the route placed from it by its episode's odometry; measured, see benchmarks/NAVIGATION.md) ...
  carrot_m: 2.0              # ... and the waypoint pushed on along that odometry to the first node at least 2 m from it (pure pursuit's carrot; 0: T's waypoint) ...
  carrot_turn: 0.6           # ... but no further than where that odometry has turned 0.6 rad (a carrot beyond a corner pulls the robot across it)
  anchor_unmatched: odometry # ... where the route's first node's frame matches no feature, beyond the paper: that node stands where the wheels carried the last node whose frame matched (at most 40 steps and 4 m back; else as p), the waypoint placed by the odometry from it (p: that node at the robot, turned as P says; waypoint: P asked about the waypoint itself, which behind the robot it puts ahead; 46 goals of the town's 120 against 39, p 42; see benchmarks/NAVIGATION.md)
  verify: 4                  # with geometry: o_G, and o_t at a trip's start, go to whichever of T's 4 best matches shares the most agreeing features (0: T's best)
  search_turn: 1.2           # ... rad/s: turn in place to find the waypoint's view when none of its features matched ...
  search_after: 2            # ... for 2 steps in a row (P says "ahead" for a waypoint behind; 0 rad/s: off)
  relocalize_matches: 25     # ... and mid-trip, o_t moves to another part of the graph only where 25 features agree with that node's frame (0: T's best)
  recheck_start: true        # ... and a trip that started on fewer than that looks globally on its first relocalize_after steps until a node verifies
  still_m: 0.5               # beyond the paper, m: mid-trip, no global relocalization while the robot drove less than this over the last relocalize_after steps (turning on the spot it is where it was; 0: off; measured, see benchmarks/NAVIGATION.md)
  relocalize_agree: 1        # ... and a verified global relocalization away from o_t moves it only once this many searches in a row agree, each among the nodes around the one before (1: the first does; measured: fewer goals, see benchmarks/NAVIGATION.md)
  relocalize_trail: 0        # ... and only where T matches the robot's view from this many steps back to a node near the new one at least as well as to one near o_t's (0: off; measured: as many good relocalizations held back as bad, see benchmarks/NAVIGATION.md)
  trail_by: t                # ... judged by T's best match for that view around each (t), or by the most agreeing ORB features between it and T's 4 best nodes around each (features; measured: as many goals, see benchmarks/NAVIGATION.md)
  unmatched: verified        # where nothing around o_t's node matches under local_threshold (and no global search moves it), beyond the paper: o_t goes to whichever of T's `verify` best poor matches shares the most agreeing features with the view, else stays on its node (verified; measured: 26 goals of 85 against 21, see benchmarks/NAVIGATION.md); best: T's best of them (the paper); hold: stays; driven: T's best of the nodes along the last matched node's episode as far from it by odometry as the robot drove since (measured: as many goals as best)
  match_budget: 4            # beyond the paper, with geometry: at most 4 feature matches (view against node frames) in one step's localization; a search beyond them asks only nodes matched already this step (0: no limit; verified without it: a p95 of 24.5 ms against 20.8 on the robot's trips, see benchmarks/NAVIGATION.md)
  verify_by: t               # beyond the paper, with geometry: a search verifies the `verify` candidates T puts nearest (t), or those whose embeddings look most alike by cosine (cosine: the place truly at the robot was among them on 38% of the lost steps against 21%, but the trips reached 25 goals of 85 against 26, see benchmarks/NAVIGATION.md)
  goal_matches: 40           # beyond the paper, with geometry: the goal photo also joins the nodes (of the `candidates` nearest) whose frames share this many agreeing features with it, whatever T says (0: off; T put the place of 6 of 40 park goal photos, taken at another hour than the outing, 40-50 steps off; measured, see benchmarks/NAVIGATION.md)
  cross_matches: 0           # ... and a local step moves o_t off its episode's own edges (across a merge or a shortcut) only where that node's frame shares this many agreeing features with the view (0: T decides; measured: fewer goals, see benchmarks/NAVIGATION.md)
  spin_max: 6.3              # rad: at most a full turn in place (search turns, turn edges; 0: no limit) ...
  spin_reset: 1.0            # ... until the robot has driven 1 m (odometry) from where it last turned in place
  localization: prior        # the paper's, with the temporal prior above; filter: a belief over the nodes (beyond the paper) ...
  filter_move: 0.5           # ... of which at most this share moves along a node's edges per step ...
  filter_floor: 0.02         # ... weighed by this + exp(-d / 4) for T's distance d (in expectation) ...
  filter_scale: 4.0
  filter_support: 64         # ... on the 64 most-believed nodes and the global candidates
  turn_commit: true          # beyond the paper: a turn on the spot goes on the way it started, up to a full turn (o_t's node changes as it turns; with collect.spin_every's many turn edges the plan reversed its turns twice as often without it; measured, see benchmarks/NAVIGATION.md)
  turn_hold: 0.0             # beyond the paper, rad: a turn on the spot of more than this (near a half turn, either way as short) goes the way the robot already turns, and a turn edge's turn goes on while its far node is the plan's (0: off; measured: fewer goals, see benchmarks/NAVIGATION.md)
  look_around: 8             # beyond the paper, with geometry: a trip whose first view verifies weakly (its best match shares fewer than look_matches agreeing features) turns on the spot through 8 stops of a full turn first ...
  look_matches: 20
  look_enough: 60            # ... (ending early at a view that shares this many) and sets out facing the view that matched best (0: off; measured, see benchmarks/NAVIGATION.md) ...
  look_share: 0.25           # ... where the look takes at most this share of the trip's time (a shorter trip does not look)
  look_for: match            # ... and faces the view that matched best (match), or, looking on every trip, the verified view whose plan to the goal is cheapest (route; measured: 22 goals of 85 against 21, see benchmarks/NAVIGATION.md)
  place_exit: false          # beyond the paper: at a node with turn edges, the way out of the place chosen once (cheapest to the goal, ahead), turned to by odometry and driven 1.5 m or 8 s whatever o_t does (measured: 12 goals of 85 against 21, see benchmarks/NAVIGATION.md)
  follow_route: 0            # beyond the paper: o_t is looked for first among the last step's plan (its first this many nodes within local_radius steps, and the nodes o_t stood on the last 3 steps), and around its node only after relocalize_after steps in a row without a match there (0: off; measured at 8: as many goals, lost more, see benchmarks/NAVIGATION.md)
  face_near: 0.0             # beyond the paper, m: a waypoint this near the robot (a turn edge's far node, where a spin turned) is faced on the spot, turned to the heading its frame was taken at (0: its bearing, which at the robot's feet is noise; measured at 0.3: 19 goals of 85 against 22, see benchmarks/NAVIGATION.md)
  turn_seen: 0               # beyond the paper, with geometry: a plan starting with a turn on the spot whose far node's frame shares this many agreeing features with the view, faced within 0.3 rad by the compass, starts from that node: the turn is done (0: off; measured at 25: 42 goals of 160 against 41, see benchmarks/NAVIGATION.md)
  back_leg: 3.0              # beyond the paper, m, with geometry and odometry_edges: where the plan from a first node whose frame the view matches by 30 features goes back along one episode (each next node behind by its odometry) this far or more, turn round and drive that whole stretch by the episode's odometry, committed, then plan again (0: off; measured: town 74 goals of 180 against 70, park 13 of 90 against 14, ving eval 9 of 15 against 8, see benchmarks/NAVIGATION.md)
  back_links: true           # ... counting a verified link or a shortcut between two nodes of one episode as part of the stretch, placed by that episode's odometry along its edges (false: along edges only)
  cross_seen: 0              # beyond the paper, with geometry and odometry_edges: a plan starting with an edge across episodes (a verified link, a shortcut: no odometry) whose far node's frame shares this many agreeing features with the view starts from that node, the waypoint along its episode's odometry (0: off; measured at 10: the town's 180 trials 74 goals against 70, the park's 90 12 against 14, `ving eval` 4 of 15 against 8; see benchmarks/NAVIGATION.md)
  local_matches: 0           # beyond the paper, with geometry: a poor local match whose node (unmatched's pick) shares this many agreeing features with the view counts as matched, so no global search follows (0: off; measured at 25 and 40: 21 and 22 goals of 85 against 22, see benchmarks/NAVIGATION.md)
  route_margin: 0.0          # beyond the paper, steps: a node off the last step's plan is o_t, and the plan starts from it, only where T puts it this much nearer than the plan's best node (0: off; measured at 4 and 8: 23 and 20 goals of 85 against 22, see benchmarks/NAVIGATION.md)
  across_steps: 0.0          # beyond the paper, steps: an edge between two episodes' nodes (a merge, a shortcut) costs this many more in the plan, so that routes change episode only where that saves as much (0: off, T's weights; measured at 30: 46 goals of 120 against 40 on a 60 min town graph, 47 against 47 on a 20 min one, 6 of 40 against 8 in the park, see benchmarks/NAVIGATION.md)
  motion_gate: 0.0           # beyond the paper, m, with geometry: from a node whose frame the view shares gate_anchor agreeing features with, the wheel odometry places the robot along that node's episode; a local candidate of it further than this (+ a tenth of the way driven) costs gate_weight steps a metre beyond, a node the episode's odometry does not reach gate_other steps, for gate_m of driving (0: off; measured at 1.0: 20 goals of 85 against 22, see benchmarks/NAVIGATION.md) ...
  gate_anchor: 40
  gate_weight: 5.0
  gate_other: 4.0
  gate_m: 15.0
  gate_global: false         # ... and a mid-trip global search goes nowhere the gate penalises (measured with motion_gate 1.0: 23 goals of 85 and 14 of the next 75, against 22 and 19)
  plan_from: joined          # beyond the paper: the plan starts at o_t's node (o_t), or at whichever of T's `connect` best nodes is cheapest to the goal counting T's distance to it (joined: the paper's; measured: o_t reached 41 goals of 160 against 41, see benchmarks/NAVIGATION.md)
  start_connect: 20          # o_t joins the graph for the plan's start by its 20 most-traversable nodes (0: `connect`'s 5, as o_G does; with `start_odometry`: 27 goals of 85 against 22, 21 of the next 75 against 19, 14 of a third 50 against 14; alone 20 of 85, see benchmarks/NAVIGATION.md)
  start_odometry: 2.0        # beyond the paper, m: the plan's start candidates along o_t's node's episode, and that episode's nodes within 2 m, weighed by its odometry from where the robot stands (at o_t's node, turned as the compass says): the steps to turn to, drive to and turn to each, not T's guess (0: off, T's; at 1 and 3 m: 24 and 22 goals of 85, alone 20, see benchmarks/NAVIGATION.md)
  reverse_speed: 0.0         # beyond the paper, m/s: where the plan goes back along an episode, back up along it by that episode's odometry, the recorded view ahead of the camera (0: off; turn and drive)

eval:                        # `ving eval`: the paper's table in the embedded world
  explore_minutes: 20.0      # teleop exploration of each eval seed: the place's prior data
  finetune_steps: 1500       # training on it, from the shipped source model
  policy_steps: 1500         # behaviour cloning for "direct actions"
  radius: 3.0                # m: success = declared reached within this of the goal
  tolerance: 0.1             # start-goal shortest-path distance within d +- 10%
  way_seen: 0.0              # >0: only trips whose shortest path the robot's memory shows the right way round (frames within 1.5 m facing within 45 deg) for this share (0: any; at 0.8 the town's 120 trials reached 51 goals against 47, see benchmarks/NAVIGATION.md)
  arrival_deg: 60.0          # the goal photo looks within 60 deg of the way the shortest path arrives (180: any way)
  timeout_base_s: 30.0       # robot time per trial: 30 s + 3 s per metre of expert path
  timeout_per_m_s: 3.0
  gen_chunk_minutes: 2.0     # --generalization: finetune + rebuild after every 2 min of practice (learner.min_new_frames)
  season: drawn              # trials' season: drawn (each its own, as every figure in the README before 2026-12-18's) | explored (the exploration's: the robot evaluated in the visit it explored and practised in)
  hour_window: 0.0           # h: 0, each trial's hour drawn over sim.conditions.hours | >0, within this of the exploration's first episode's hour (with season: explored, the light the robot explored in: 53 goals of the town's 120 against 47)

mission:                     # patrols and deliveries (agent/missions.py)
  misfire_grace_s: 600.0     # a run missed by up to 10 min is run late (once, coalesced); later is missed
  timezone: UTC              # the zone mission files' times are written in
  thumb_width: 160           # px, report thumbnails
  change_threshold: 0.15     # discrepancy this far above a goal's earlier runs reports a change

robots:                      # real robots through LeRobot (agent/lerobot_robots.py)
  rate_hz: 5.0               # control rate, as the sim's
  link_timeout_s: 1.5        # no fresh telemetry for this long: link lost, robot stopped
  stale_frame_s: 1.5         # the same camera frame for this long: stale camera, robot stopped
  earthrover:                # EarthRover Mini Plus, Frodobots SDK
    sdk_url: http://localhost:8000
    max_linear: 1.0          # m/s at command 1.0 (measure: drive at 1.0 for 5 s, divide)
    max_angular: 1.5         # rad/s at command 1.0 (measure: time one turn at 1.0)
    angular_sign: 1.0        # -1 if a positive angular command turns the rover right
    wheel_diameter: 0.1      # m, for odometry from wheel RPMs
  lekiwi:                    # LeKiwi, through LeKiwiClient (ZMQ)
    remote_ip: 192.168.1.10  # the robot's Raspberry Pi running lekiwi_host
    max_linear: 0.3          # m/s (LeKiwi's fast setting)
    max_angular: 1.57        # rad/s (90 deg/s)

practice:                    # `ving practice`: self-practice in a new place (paper V-B)
  explore_minutes: 20.0      # teleop first, when the site holds less than this (the paper's 20)
  goal_strategy: [uniform]   # the paper: previously seen images; add curriculum and/or weak
  min_steps: 8.0             # a self-goal at least 8 steps (graph) away
  min_reachable: 0.25        # beyond the paper: a start must reach a quarter of the graph, or the robot drives about first (a start in a corner of it picked goals metres away, over and over)
  curriculum_start: 20.0     # first goals within 20 steps ...
  curriculum_max: 120.0      # ... growing up to 120
  curriculum_growth: 1.25    # x1.25 when the rolling success is at least ...
  curriculum_up: 0.6
  curriculum_down: 0.3       # ... and narrowed again at or below this
  rolling: 10                # trips in the rolling success
  weak_power: 1.0            # weak: prefer goals near few visits and past failures
  swap_check: true           # newest promoted model and graph at each episode boundary
  learner_restarts: 3
  max_speed: 0.0             # sim: robot time at most this many times wall time (0: no limit)
  adapt_first: true          # beyond the paper: before the first self-goal, wait for one finetune on the exploration and its graph (the source model's graph of a new place is full of false links; measured, see benchmarks/NAVIGATION.md)

learner:                     # the background learner (`ving learner`, APScheduler jobs)
  mode: finetune             # finetune (ViNG-Finetune) | target (from scratch) | source (no training)
  check_s: 20.0              # look for new experience every 20 s
  min_new_frames: 600        # 2 minutes of new robot time start a finetune
  finetune_steps: 300
  source_site: ""            # a site of the source place mixed in (empty: none)
  source_share: 0.5          # half the training frames from the source site when there is one
  promote_margin: 0.02       # a candidate may be 0.02 worse on a metric and still be promoted
  promote_on: [ordering_acc, bin_acc_pm2]
  rebuild_new_frames: 600    # rebuild the graph with new observations every 2 minutes of them
  fail_penalty: 10.0         # steps added to an edge per failure in practice
  fail_remove: 3             # ... removed after 3
  fail_frames: 3             # a failure follows an edge to a rebuilt graph within 3 frames
  keep_graphs: 5             # graph builds kept, newest first (0: all) ...
  keep_checkpoints: 5        # ... and checkpoints, besides the promoted one and those the kept graphs were built with
  threads: 1                 # torch threads: one core for the learner, one for the robot
  nice: 10                   # niceness, where scheduling is normal
  scheduling: idle           # Linux SCHED_IDLE: the learner gets only the CPU time the robot leaves (normal: nice alone; measured, see benchmarks/NAVIGATION.md)
