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
  augment: 1.0               # per-frame lighting jitter, so T looks at places, not at the light
  t_learning: supervised     # or td
  max_pairs: 16384           # late fusion: all 128 x 128 ordered pairs
  val_fraction: 0.2          # episodes held out for the offline metrics
  eval_pairs: 1500
  eval_every: 0
  seed: 0
  threads: 0
