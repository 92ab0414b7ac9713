# smoke: seconds, for tests. A short road, few vehicles, a tiny model.
seeds: [0]
sim:
  map: four_lane
  vehicles: 20
  agents: 2
  max_steps: 100
bev:
  size: 64
  meters: 32.0
  ego_offset: 12.0
comm:
  eval_every: 5  # range decisions within a short run
  # the one-step KL: it has a value from the first policy step, where the paper error
  # waits comm.error_window (10) steps, two decisions of a 60-step run
  error: kl
  c: 4.0  # nats
model:
  size: XS
  image: 32
  horizon: 5
  threads: 1
train:
  steps: 60
  batch: 4
  length: 8
  prefill: 20
  train_ratio: 8.0
  replay_capacity: 5000
  log_every: 20
  checkpoint_every: 30
eval:
  steps: 40
  horizons: [2, 5, 10]
  context: 3
