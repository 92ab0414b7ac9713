# info: a task where what an agent knows of the others matters (docs/experiments.md,
# "A task where information matters"). The agents are slower than the traffic (8 m/s on
# a 13.9 m/s road) and their routes change lane up to four times, so each change crosses a lane
# whose traffic comes up from behind, outside a forward field of view; the BEV reaches
# 16 m behind the ego, so sharing and the full observation can show those cars. Measured
# by callwm bench information --preset info --json (the scripted driver in local, oracle
# and full); its training is drive's.
seeds: [0, 1, 2]
sim:
  map: four_lane
  vehicles: 150
  agents: 4
  max_steps: 400
  lane_changes: 4  # at most four changes on a 150 m route
  agent_max_speed: 8.0  # m/s: the traffic behind is faster than the agents
  reward:
    target_speed: 6.0  # m/s: progress paced below the agents' top speed, so a change
    # that waits for a gap can still make its waypoints' pace (Fleet.due_waypoints)
bev:
  size: 64  # 1.6 px per metre
  meters: 40  # 24 m ahead of the ego, 16 m behind: what comes up behind is in the window
  ego_offset: 16
model:
  actor_lr: 1.0e-4
  critic_lr: 1.0e-4
  size: XS
  image: 32  # the BEV at 0.8 px per metre for the model
  wm_lr: 3.0e-4
  threads: 1
  vehicle_weight: 5.0
  route_weight: 5.0
train:
  steps: 6000
  batch: 4
  length: 32
  prefill: 500
  prefill_hold: 5
  pretrain: 500
  train_ratio: 14.0
  replay_capacity: 20000
  log_every: 50
  checkpoint_every: 1000
  validate_every: 500
comm:
  c: 21.0  # the paper error, as quick (docs/communication.md, "The prediction error and c")
  eval_every: 100
eval:
  steps: 3200  # ~160 agent episodes per run
  prediction_steps: 400
  validation_steps: 400
  horizons: [5, 30, 60]
  context: 5
