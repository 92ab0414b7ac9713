# paper: the sizes of the paper's experiments, for a GPU (appendix "Experiments Details").
seeds: [0, 1, 2]
sim:
  map: town04  # the 150 m section of Town04's four-lane highway, traffic over the whole town
  vehicles: 250  # the world of the curriculum's last stage, which evaluation runs in
  agents: 10
  max_steps: 1000
bev:
  size: 128
model:
  size: L
  image: 128
train:
  steps: 300000
  batch: 16
  length: 64
  prefill: 5000
  train_ratio: 512.0
  replay_capacity: 70000  # 7 x 128 x 128 uint8 frames: ~7.5 GiB, under the 8 GiB replay bound
  log_every: 1000
  checkpoint_every: 10000
  curriculum:  # the paper's warm start (appendix "Pre-training")
    - {step: 0, vehicles: 50, ego_path: fixed, waypoints: false}
    - {step: 80000, vehicles: 150, waypoints: true}
    - {step: 170000, vehicles: 250, ego_path: random}
comm:
  eval_every: 2000  # the paper evaluates the range every 2k steps: of training, so 150
  # decisions in 300k steps whatever the episode length (sim.max_steps)
eval:
  steps: 15000  # the paper's evaluation length
  prediction_steps: 2000
  horizons: [5, 30, 60]
  context: 5
