# The CPU default: the `cnn` (cpu encoder, GRU 128) at 64x64 on the embedded simulator, 32 envs in
# the learner's process x 32 steps = 1,024 steps per update, PPO 4 epochs in 2 minibatches of 512
# (16 sequences of 32 steps), the convolutions and the GRU's input projection in bf16 where the CPU has it
# (precision: auto). These are TrainConfig's defaults, spelled out; chosen by measurement
# (bench/train_speed.py, README "Training throughput").
budget: cpu-1M
steps: 1000000
workers: 32
rollout: 32
vector: in_process
threads: 2
checkpoint_every: 50
val_every: 100
val_episodes: 48
env:
  width: 64
  height: 64
  procedural_scenes: 8
  episodes_per_scene: 24
  reward: {scheme: explore-till-seen-count}
model: {name: cnn, cnn_encoder: cpu, hidden: 128, precision: auto}
ppo: {num_minibatches: 2, seq_len: 32, epochs: 4}
