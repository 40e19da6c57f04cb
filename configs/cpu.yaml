# The CPU profile: laid over ving.yaml by default (`--profile cpu`); `--profile paper` uses the
# paper's MobileNet at 160x120 with early fusion, a GPU configuration (DESIGN.md's measurements:
# ~23 training samples/s on 2 cores). Chosen with benchmarks/learner_speed.py.
model:
  encoder: compact           # four stride-2 convolutions
  fusion: late               # one encoder pass per image; pairs scored by the head
  width: 96
  height: 72
  latent: 256
  hidden: 256
train:
  lr: 3.0e-4                 # 3x the paper's: a CPU trains for thousands of steps, not hundreds of thousands
