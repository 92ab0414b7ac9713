# quick: the paper's system end to end on a 2-core CPU in about half an hour
# (callwm compare --preset quick: 32 minutes, docs/experiments.md). Small model and
# resolution, chosen by measurement: an XS update (world model + actor-critic) at 32x32
# with batch 8x16 costs ~0.3 s here, a 64x64 S one several seconds.
seeds: [0]  # five runs in three rounds of two; seeds=[0,1]: ten runs in five rounds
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
  size: XS
  image: 32
  wm_lr: 3.0e-4  # 3x the paper's 1e-4: a short CPU run needs the world model to learn fast
  actor_lr: 1.0e-4  # 3e-5 hardly moves the policy in a few thousand updates
  critic_lr: 1.0e-4
  threads: 1  # on a CPU shared with other jobs, one thread avoids oversubscribing it
  # (docs/world-model.md, "Speed"); compare then trains one run per core (--jobs)
  vehicle_weight: 5.0  # without it the XS model predicts empty roads at this budget
train:
  steps: 2000
  batch: 4  # 4 x 32: the same transitions per update as 8 x 16, in longer sequences
  length: 32
  prefill: 500
  prefill_hold: 5  # held random actions: the prefill sees the road at several speeds
  pretrain: 500  # world-model updates on the prefill before the actor starts
  train_ratio: 20.0  # ~940 updates after the warm-up, ~1,440 in all (bf16 and the one-hot
  # lookup make an XS update ~1.6x cheaper where the CPU has bf16 instructions)
  replay_capacity: 20000
  log_every: 50
  checkpoint_every: 1000
comm:
  c: 21.0  # the paper error (K = 10) of the worst quarter of slots; docs/communication.md
  eval_every: 100  # 20 range decisions in a run (the paper: 150 in 300k steps)
eval:
  steps: 3200  # ~160 agent episodes; the scripted driver's success interval: +-5 points
  prediction_steps: 400  # the keep-lane drive of prediction accuracy: with its open-loop
  # predictions a step costs about twice a testing step (200 against 98 ms, loaded CPU)
  horizons: [5, 30, 60]
  context: 5
  maps: []  # the main road only, so evaluation costs what 400 steps on three roads did;
  # --set 'eval.maps=[two_lane,crossroad]' adds the generalisation table
