# The study's CPU-scale task (issue 16): the CPU default agent and PPO (configs/cnn-cpu.yaml) on the
# embedded simulator's procedural apartments, 4 actions (no look actions, horizon 0), easy episodes
# only (the start's path shorter than the split's 20th percentile), 32 train scenes x 48 episodes,
# validated on the 307 easy episodes of 32 val scenes. How it was chosen: README, "The study's task".
# The study's runs trained in float32, before the CPU default took bf16 where the CPU has it.
budget: cpu-1M
steps: 1000000
workers: 32
rollout: 32
vector: in_process
threads: 2
checkpoint_every: 50
val_every: 100
val_episodes: 400
env:
  width: 64
  height: 64
  n_actions: 4
  difficulties: [easy]
  procedural_scenes: 32
  episodes_per_scene: 48
  reward: {scheme: explore-till-seen-count}
model: {name: cnn, cnn_encoder: cpu, hidden: 128, precision: float32}
ppo: {num_minibatches: 2, seq_len: 32, epochs: 4}
