# drive: quick trained three times longer, with its route weighted in the image loss, for
# learning to drive (callwm bench learn --preset drive; docs/training.md, "What a CPU
# budget learns"). On the empty road a local run of it reaches 88-94 % success within 10
# minutes on both cores, and the policy it selects in 20 scores 84.7-91.6 % over about 165
# evaluation episodes (three runs, two seeds; 91.4-94.4 % in three seeds with
# sim.reward.ttc=motion and 800-step validations, eval.validation_steps=800); without the route weight it levels off at 72 % (lane keeping, no
# lane change). At 150 vehicles it passes keeping lane and speed (61.5 %) at 9 minutes;
# its selected policy after an hour: 84 %, 0.19 % collisions.
seeds: [0, 1]  # two seeds: the finding says in how many LSI beats local
sim:
  map: four_lane
  vehicles: 150  # the paper's density: ~3 vehicles in every 32 m window
  agents: 4
  max_steps: 400
bev:
  size: 32  # rendered at the model resolution
  meters: 16  # 2 px per metre: a car is 10x4 px (at 1 px/m, 5x2 px, the XS world model
  # hardly learned vehicles in this budget: recon IoU 0.05-0.09 against 0.33 here)
  ego_offset: 6  # the paper's proportion (12 of 32 m)
model:
  actor_lr: 1.0e-4  # 3e-5 hardly moves the policy in a few thousand updates
  critic_lr: 1.0e-4
  size: XS
  image: 32
  wm_lr: 3.0e-4  # 3x the paper's 1e-4: a short CPU run needs the world model to learn fast
  threads: 1  # on a CPU shared with other jobs, one thread avoids oversubscribing it
  # (docs/world-model.md, "Speed"); compare then trains one run per core (--jobs)
  vehicle_weight: 5.0  # without it the XS model predicts empty roads at this budget
  route_weight: 5.0  # without it the XS model hardly reconstructs its route, and its reward
  # head cannot tell the route's lane from the next one: no lane change is learned
train:
  steps: 6000  # ~2,900 updates with the warm-up
  batch: 4  # 4 x 32: quick's transitions per update in longer sequences
  length: 32
  prefill: 500
  prefill_hold: 5  # held random actions: the prefill sees the road at several speeds
  pretrain: 500  # world-model updates on the prefill before the actor starts
  train_ratio: 14.0  # quick's former ratio, with which the figures above were measured
  # (quick spends its bf16 speed on 20); drive at 20 is not measured yet
  replay_capacity: 20000
  log_every: 50
  checkpoint_every: 1000
  validate_every: 500  # the run ends with its best policy on a validation seed: a short
  # run's success moves by tens of points between evaluations (callwm.marl.selection)
comm:
  c: 21.0  # the paper error, as quick (docs/communication.md, "The prediction error and c")
  eval_every: 100  # 20 range decisions in a run (the paper: 150 in 300k steps)
eval:
  steps: 3200  # ~160 agent episodes; the scripted driver's success interval: +-5 points
  prediction_steps: 400
  validation_steps: 400  # each of train.validate_every's validations
  horizons: [5, 30, 60]
  context: 5
