# The study's RGB ResNet18 agent with ngu-till-seen (spec sections 3-5): gamma_E = gamma_I = 0.99, d = 0.98,
# beta_E = 1, beta_I = 1.0, advantage normalisation off; 50M steps on RoboTHOR 2021
budget: study-50M
steps: 50000000
workers: 32
rollout: 256
val_split: val
checkpoint_every: 50
val_every: 250
val_episodes: 1800
ppo: {lr: 3.0e-4, lr_end: 3.0e-6, gamma: 0.99, gamma_intrinsic: 0.99, beta_extrinsic: 1.0, beta_intrinsic: 1.0, gae_lambda: 0.95, epochs: 4, value_coef: 0.5, entropy_coef: 0.01, clip: 0.1, value_clip: 0.1, max_grad_norm: 0.5, num_minibatches: 16, normalize_advantages: false}
env:
  sim: thor
  width: 224
  height: 224
  dataset_dir: data/robothor-2021
  split: train
  reward: {scheme: ngu-till-seen}  # the study's coefficients; add r_expl, r_goal_seen, ... to change them
model:
  name: rgb-resnet18
