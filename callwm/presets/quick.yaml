# quick: the paper's system end to end on a 2-core CPU in minutes.
seeds: [0, 1]
sim:
  map: four_lane
  vehicles: 60
  agents: 4
  max_steps: 400
bev:
  size: 64
model:
  size: XS
  image: 64
train:
  steps: 3000
  batch: 8
  length: 32
  prefill: 300
  train_ratio: 16.0
  replay_capacity: 100000
  log_every: 100
  checkpoint_every: 1000
eval:
  steps: 400
  horizons: [5, 30, 60]
  context: 5
