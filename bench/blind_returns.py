"""What a blind agent earns: episode return and success of policies that never look at the frame
(Stop with probability p each step, else a uniformly random move), per reward scheme, on the
easy train episodes of the `train_easy.py` setup.

Why: PPO settles early on whatever a policy that cannot yet see does best. If stopping at once pays
about as much as wandering, the agent learns to stop at once before it learns to see.

Run: .venv/bin/python bench/blind_returns.py [--reward baseline explore-till-seen-count] [--actions 4]
"""

from __future__ import annotations

import argparse

from dataclasses import replace

import numpy as np

from objnav_data.env import make_env
from objnav_train.evaluate import spread_indices
from train_easy import easy_env  # the same task as the training bench (bench/ is on the path when run)
from arg_types import fraction, positive_int  # bench/, the script's directory


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--reward", nargs="+", default=["baseline", "explore-till-seen-count"])
    ap.add_argument("--actions", type=positive_int, default=4, choices=(4, 6))
    ap.add_argument("--episodes", type=positive_int, default=240, help="easy train episodes, spread over the scenes")
    ap.add_argument("--scenes", type=positive_int, default=24)
    ap.add_argument("--stop-probs", type=fraction, nargs="+", default=[1.0, 0.25, 0.1, 0.05, 0.02])
    args = ap.parse_args()
    for reward in args.reward:
        env = make_env(replace(easy_env(reward, args.scenes, args.actions), order="sequential"))
        stop = env.action_names.index("Stop")
        indices = spread_indices(len(env.episodes), args.episodes)
        for p in args.stop_probs:
            rng = np.random.default_rng(0)
            returns, success, length, seen = [], [], [], []
            for k in indices:
                env.reset(options={"episode_index": k})
                total, done = 0.0, False
                while not done:
                    action = stop if rng.random() < p else int(rng.integers(stop))
                    _, r, term, trunc, info = env.step(action)
                    total += r
                    done = term or trunc
                returns.append(total)
                success.append(info["success"])
                length.append(info["episode_length"])
                seen.append(info["target_seen"])
            print(f"{reward:>26} {args.actions} actions, Stop p={p:<5}: return {np.mean(returns):6.3f} "
                  f"(s.e. {np.std(returns) / np.sqrt(len(returns)):.3f})  success {np.mean(success):.3f}  "
                  f"length {np.mean(length):5.1f}  target seen {np.mean(seen):.3f}  over {len(indices)} episodes")
        env.close()


if __name__ == "__main__":
    main()
