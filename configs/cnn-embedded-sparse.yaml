# CPU-sized: the small CNN on the embedded simulator, sparse reward (a few hundred thousand steps)
budget: cpu-300k
steps: 300000
workers: 2
rollout: 128
checkpoint_every: 20
val_every: 40
val_episodes: 48
ppo: {num_minibatches: 2, normalize_advantages: false}
env:
  width: 64
  height: 64
  procedural_scenes: 8
  episodes_per_scene: 24
  reward: {scheme: sparse}  # the study's coefficients; add r_expl, r_goal_seen, ... to change them
model:
  name: cnn
