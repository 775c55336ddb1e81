"""Fixed seeds give the same recorded episodes (every decoded value) and the same trained weights
and losses, bit for bit, as the stored digests; see `behaviour_digest.py` for what is digested.

History of `tests/data/behaviour_digests.json`: written by the code before the layout redesign
(commit bac5a08) from exactly these commands (in the old spelling of the flags, e.g. `--set
procedural_scenes=1` for `--set env.procedural_scenes=1`), and matched by the redesigned code.
The throughput work then replaced the GRU's packed-segment path with a masked step loop (within
3e-7 of it, 2.6x faster): with the old path put back, all seven digests still matched the
pre-redesign ones; with the new one the two scripted recordings match and the five that depend
on learnt weights (the live run's recording, the four runs) were written anew. The AI2-THOR
compatibility work (issue 17) clamps LookUp/LookDown at the camera's limits and succeeds, as AI2-THOR
does, where the embedded controller used to fail: the random and the live recordings were written
anew, and a step-by-step comparison with the old code showed only `last_action_success` of those
clamped looks changed (2 steps of 32 in the random recording); the weights' digests stayed. The Ray
backend (issue 19) seeds a recording's policy per episode (from the seed and the episode's number, so
any worker on any machine re-runs an episode identically), where one generator ran across a worker's
episodes: the random recording was written anew; the expert's, deterministic, stayed. The expert stopped pacing between two cells
(2026-12-17): its recording was written anew, and BC now trains on the expert's recording as the
code up to 6332c37 made it, kept in `tests/data/rec_expert_v1` (decoded, it still gives rec_expert's
old digest, a check that recordings of earlier code read the same), so BC's digests stayed. The first wave's
agent (in float32) and env processes are pinned below, so the CPU defaults can move without touching
this (as they did on 2026-12-20 to bf16 where the CPU has it).

A digest may have more than one known value: torch picks its kernels by CPU, and on an AMD EPYC
with AVX2 only (torch's capability "AVX2") the same code, packages and seeds train other bits than
on the machines the digests were first made on. The recordings of scripted policies are the same
everywhere; the five that depend on learnt weights have a second value, made on that machine from
the unchanged code (dc44bb7) and equal over two runs there. A third value of the same five comes
from an AMD EPYC of the Zen 4 kind (family 25 model 17, AVX-512 with bf16; torch's capability
"AVX512"), made from the unchanged code (cb48ec5) on 2026-12-19 and equal over two runs there; the
three scripted digests matched as they were. A new kind of CPU may need its own.
"""

import json
import shutil
from pathlib import Path

import pytest
import torch

from behaviour_digest import recording_digest, run_digest
from objnav_data.cli.record import main as record_main
from objnav_train.cli import main as train_main

EXPECTED = json.loads((Path(__file__).parent / "data" / "behaviour_digests.json").read_text())
# the expert recording as the expert made it before it stopped pacing (the code up to 6332c37; the
# recording's digest is rec_expert's old value, e47ec5fc...): BC's digest then measures the learner alone,
# on every kind of CPU with a known value for it
FROZEN_EXPERT = Path(__file__).parent / "data" / "rec_expert_v1"
RECORD = ["--episodes", "3", "--size", "32", "--num-scenes", "2", "--split", "val", "--seed", "3", "--max-steps", "60"]
# the first wave's agent and env processes, which the digests were made with
FIRST_WAVE = ["--set", "model.hidden=512", "--set", "model.cnn_encoder=small", "--set", "model.precision=float32",
              "--set", "vector=processes", "--set", "ppo.seq_len=0"]
LIVE = [*FIRST_WAVE, "--workers", "2", "--rollout", "16", "--size", "32", "--checkpoint-every", "1", "--val-episodes", "4",
        "--num-minibatches", "2", "--seed", "7", "--set", "env.procedural_scenes=1", "--set", "env.episodes_per_scene=12",
        "--set", "env.max_steps=40"]
REPLAY = [*FIRST_WAVE, "--replay-batch", "32", "--val-episodes", "4", "--num-minibatches", "2", "--seed", "7", "--checkpoint-every",
          "1"]


@pytest.fixture(scope="module")
def made(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("digests")
    assert record_main(["--out", str(d / "rec_expert"), "--policy", "expert", *RECORD,
                        "--reward", "explore-till-seen-count"]) == 0
    assert record_main(["--out", str(d / "rec_random"), "--policy", "random", *RECORD, "--reward", "baseline",
                        "--image-codec", "png"]) == 0
    assert train_main([*LIVE, "--out", str(d / "live"), "--steps", "96", "--record", str(d / "rec_live"),
                       "--reward", "explore-till-seen-count"]) == 0
    assert train_main([*LIVE, "--out", str(d / "rnd"), "--steps", "64", "--reward", "rnd-till-seen"]) == 0
    assert train_main(["--source", "replay", str(d / "rec_live"), "--objective", "ppo", "--out", str(d / "replay_ppo"),
                       "--steps", "64", *REPLAY]) == 0
    shutil.copytree(FROZEN_EXPERT, d / "rec_expert_v1")  # replay writes nothing there, but tests/data stays as it is
    assert train_main(["--source", "replay", str(d / "rec_expert_v1"), "--objective", "bc", "--inflection-weighting",
                       "--out", str(d / "replay_bc"), "--steps", "64", *REPLAY]) == 0
    return d


def check(name: str, digest: str) -> None:
    known = EXPECTED[name]
    assert digest in known, (f"{name}: digest {digest} is none of the {len(known)} known for it; torch's kernels "
                             f"on this CPU ({torch.backends.cpu.get_cpu_capability()}) give other bits, or the "
                             "behaviour changed (see the module docstring)")


@pytest.mark.parametrize("name", ["rec_expert", "rec_random", "rec_live"])
def test_recordings_unchanged(made, name):
    check(name, recording_digest(made / name))


def test_a_recording_made_by_earlier_code_decodes_as_it_did():
    check("rec_expert_v1", recording_digest(FROZEN_EXPERT))


@pytest.mark.parametrize("name", ["live", "rnd", "replay_ppo", "replay_bc"])
def test_trained_weights_and_losses_unchanged(made, name):
    check(name, run_digest(made / name))
