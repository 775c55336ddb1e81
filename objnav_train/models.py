"""The study's agents (spec section 3): encoder -> 1x1 compressors -> goal tiling -> GRU(512) -> heads.

- `rgb-resnet18`: frozen ImageNet ResNet18 (no pooling, no classifier) -> 512x7x7 -> 1x1 convs
  512->128->32 (ReLU); goal embedding (32) tiled to 32x7x7, concatenated -> 64x7x7 -> 1x1 conv to
  32x7x7 -> flatten (1568) -> GRU(512) -> linear policy (6 logits) and value head(s).
- `rgbd-resnet18`: the AllenAct baseline: the same RGB stream plus a depth stream (depth tiled to
  3 channels through the same frozen ResNet18, its own compressor); each stream concatenated with
  the goal tensor and 1x1-convolved to 32x7x7; both concatenated, 1x1 conv to 32x7x7 -> GRU.
- `cnn`: a small trainable CNN for CPU-sized runs, any frame size, to 32x7x7 -> the same goal
  tiling, GRU(512) and heads.
Value heads: one, or two (extrinsic, intrinsic) for the RND-style schemes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import torch
from torch import nn

from objnav_data.errors import ObjnavError
from objnav_data.typed_config import check

MODELS = ("rgb-resnet18", "rgbd-resnet18", "cnn")
N_GOALS = 12
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """The agent a run trains; its action count and value heads come from the env and the reward."""

    name: str = "cnn"  # rgb-resnet18 | rgbd-resnet18 | cnn
    hidden: int = 512  # GRU width
    goal_dim: int = 32
    encoder_weights: str = "imagenet"  # "imagenet" (local torch cache), a file path, or "random"
    initial_stop_prob: float = 0.0  # Stop's probability at initialisation (the last action); 0: uniform
    freeze_encoder: bool = False  # cnn: the encoder does not learn (the ResNet18 trunks never do)

    NAME_FIELD: ClassVar[str] = "name"

    def __post_init__(self) -> None:
        check(self.name in MODELS, "name", f"unknown model {self.name!r}; known: {', '.join(MODELS)}")
        check(1 <= self.hidden <= 8192, "hidden", f"must be from 1 to 8192, got {self.hidden!r}")
        check(1 <= self.goal_dim <= 1024, "goal_dim", f"must be from 1 to 1024, got {self.goal_dim!r}")
        check(0.0 <= self.initial_stop_prob < 1.0, "initial_stop_prob",
              f"must be in [0, 1), got {self.initial_stop_prob!r}")


def resnet18_trunk(weights: str) -> nn.Module:
    """ResNet18 without pooling and classifier (224 -> 512x7x7), frozen; weights never downloaded."""
    import torchvision

    net = torchvision.models.resnet18(weights=None)
    if weights == "random":
        pass
    elif weights == "imagenet":
        spec = torchvision.models.ResNet18_Weights.IMAGENET1K_V1
        cached = Path(torch.hub.get_dir()) / "checkpoints" / Path(spec.url).name
        if not cached.exists():
            raise ObjnavError(
                f"ImageNet ResNet18 weights not found at {cached} and they cannot be downloaded here; copy "
                f"{Path(spec.url).name} there, pass --encoder-weights PATH, or --encoder-weights random (untrained)")
        net.load_state_dict(torch.load(cached, map_location="cpu", weights_only=True))
    else:
        path = Path(weights)
        if not path.is_file():
            raise ObjnavError(f"--encoder-weights {weights}: no such file (a ResNet18 state dict, or 'random')")
        net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
    trunk = nn.Sequential(*list(net.children())[:-2])
    for p in trunk.parameters():
        p.requires_grad_(False)
    return trunk.eval()


def _compressor() -> nn.Module:
    return nn.Sequential(nn.Conv2d(512, 128, 1), nn.ReLU(), nn.Conv2d(128, 32, 1), nn.ReLU())


class SmallCNN(nn.Module):
    """Trainable CNN encoder for CPU-sized runs: any frame size -> 32x7x7."""

    def __init__(self) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Conv2d(3, 16, 5, stride=2, padding=2), nn.ReLU(),
                                 nn.Conv2d(16, 32, 3, stride=2, padding=1), nn.ReLU(),
                                 nn.Conv2d(32, 32, 3, stride=2, padding=1), nn.ReLU(),
                                 nn.AdaptiveAvgPool2d(7), nn.Conv2d(32, 32, 1), nn.ReLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class ObjectNavAgent(nn.Module):
    """Actor-critic with a recurrent core. `forward(obs, hidden, starts)` over (T, N) sequences."""

    def __init__(self, cfg: ModelConfig, n_actions: int = 6, value_heads: int = 1) -> None:
        super().__init__()
        self.cfg, self.n_actions, self.value_heads = cfg, n_actions, value_heads
        self.goal = nn.Embedding(N_GOALS, cfg.goal_dim)
        if cfg.name == "cnn":
            self.encoder = SmallCNN()
            self.encoder.requires_grad_(not cfg.freeze_encoder)
            self.rgb_compress = nn.Identity()
        else:
            self.encoder = resnet18_trunk(cfg.encoder_weights)
            self.rgb_compress = _compressor()
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1))
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1))
        if cfg.name == "rgbd-resnet18":
            self.depth_compress = _compressor()
            self.rgb_goal = nn.Sequential(nn.Conv2d(32 + cfg.goal_dim, 32, 1), nn.ReLU())
            self.depth_goal = nn.Sequential(nn.Conv2d(32 + cfg.goal_dim, 32, 1), nn.ReLU())
            self.merge = nn.Sequential(nn.Conv2d(64, 32, 1), nn.ReLU())
        else:
            self.merge = nn.Sequential(nn.Conv2d(32 + cfg.goal_dim, 32, 1), nn.ReLU())
        self.gru = nn.GRU(32 * 7 * 7, cfg.hidden)
        self.policy = nn.Linear(cfg.hidden, n_actions)
        self.value = nn.Linear(cfg.hidden, value_heads)
        nn.init.orthogonal_(self.policy.weight, 0.01)
        nn.init.zeros_(self.policy.bias)
        if cfg.initial_stop_prob > 0:
            with torch.no_grad():  # softmax(bias)[Stop] = p with the other actions equally likely
                p = cfg.initial_stop_prob
                self.policy.bias[-1] = math.log(p * (n_actions - 1) / (1 - p))

    def initial_hidden(self, n: int) -> torch.Tensor:
        return torch.zeros(1, n, self.cfg.hidden)

    def _images(self, rgb: torch.Tensor) -> torch.Tensor:
        x = rgb.permute(0, 3, 1, 2).float().div_(255.0)
        if self.cfg.name != "cnn":
            if x.shape[-2:] != (224, 224):
                x = nn.functional.interpolate(x, size=(224, 224), mode="bilinear", align_corners=False)
            x = (x - self.mean) / self.std
        return x

    def features(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        """The encoder's output (B, 512, 7, 7) for ResNet models, (B, 32, 7, 7) for the CNN."""
        if self.cfg.name == "cnn":  # a frozen cnn builds no graph either: its parameters need no grad
            return self.encoder(self._images(rgb))
        with torch.no_grad():
            return self.encoder(self._images(rgb))

    def depth_features(self, depth: torch.Tensor) -> torch.Tensor:
        """The frozen encoder's output (B, 512, 7, 7) for depth tiled to 3 channels (rgbd-resnet18)."""
        d = depth.float()
        d = d.permute(0, 3, 1, 2) if d.dim() == 4 else d.unsqueeze(1)
        d = nn.functional.interpolate(d.expand(-1, 3, -1, -1) / 10.0, size=(224, 224), mode="bilinear",
                                      align_corners=False)
        with torch.no_grad():
            return self.encoder((d - self.mean) / self.std)

    def embed(self, obs: dict, feats: torch.Tensor | None = None) -> torch.Tensor:
        """(B, 1568): the flattened 32x7x7 tensor the GRU reads.

        `obs` holds frames (`rgb`, `depth`) or the frozen encoder's stored outputs (`rgb_features`,
        `depth_features`, from `objnav-data features`), which skip the encoder.
        """
        if feats is None:
            feats = obs["rgb_features"].float() if "rgb_features" in obs else self.features(obs["rgb"])
        b = feats.shape[0]
        goal = self.goal(obs["goal"].long()).view(b, -1, 1, 1).expand(-1, -1, 7, 7)
        f = self.rgb_compress(feats)
        if self.cfg.name == "rgbd-resnet18":
            fd = obs["depth_features"].float() if "depth_features" in obs else self.depth_features(obs["depth"])
            x = torch.cat([self.rgb_goal(torch.cat([f, goal], 1)),
                           self.depth_goal(torch.cat([self.depth_compress(fd), goal], 1))], 1)
        else:
            x = torch.cat([f, goal], 1)
        return self.merge(x).flatten(1)

    def forward(self, obs: dict, hidden: torch.Tensor, starts: torch.Tensor):
        """obs tensors shaped (T, N, ...), starts (T, N) 1.0 where an episode begins.

        Returns logits (T, N, A), values (T, N, heads), the last hidden state. The hidden state is
        zeroed at every episode start, step by step, so a sequence may span episodes.
        """
        t, n = starts.shape
        flat = {k: v.reshape(t * n, *v.shape[2:]) for k, v in obs.items()}
        x = self.embed(flat).view(t, n, -1)
        hidden = hidden * (1.0 - starts[0]).view(1, n, 1)
        if t == 1 or not bool(starts[1:].any()):
            h, hidden = self.gru(x, hidden)
        else:
            h, hidden = self._gru_segments(x, hidden, starts)
        return self.policy(h), self.value(h), hidden

    def _gru_segments(self, x: torch.Tensor, hidden: torch.Tensor, starts: torch.Tensor):
        """The GRU over (T, N) steps with resets inside: every episode segment becomes its own packed
        sequence (zero state, or the carried state for each column's first one), so one GRU call
        covers them all instead of one call per reset."""
        t, n = starts.shape
        begins = starts.bool().clone()
        begins[0] = True
        col, t0 = begins.T.nonzero(as_tuple=True)  # segments ordered by column, then time
        new_col = col[1:] != col[:-1]
        first = torch.cat([new_col.new_ones(1), new_col])  # each column's first segment
        last = torch.cat([new_col, new_col.new_ones(1)])  # and its last
        end = torch.cat([t0[1:], t0.new_full((1,), t)])
        end[last] = t
        lengths = end - t0
        offsets = torch.arange(int(lengths.max()))
        rows = (t0[None] + offsets[:, None]).clamp_max(t - 1)  # (L, S) time index of each padded step
        cols = col[None].expand_as(rows)
        h0 = torch.zeros(1, len(col), hidden.shape[-1], dtype=x.dtype)
        h0[:, first] = hidden[:, col[first]]
        packed = nn.utils.rnn.pack_padded_sequence(x[rows, cols], lengths, enforce_sorted=False)
        out, h_n = self.gru(packed, h0)
        out, _ = nn.utils.rnn.pad_packed_sequence(out, total_length=len(offsets))
        valid = offsets[:, None] < lengths[None]
        h = x.new_empty(t, n, out.shape[-1])
        h[rows[valid], cols[valid]] = out[valid]
        return h, h_n[:, last]


def make_agent(cfg: ModelConfig, n_actions: int = 6, value_heads: int = 1) -> ObjectNavAgent:
    """The agent for `cfg` with `n_actions` logits and `value_heads` (2: extrinsic and intrinsic)."""
    return ObjectNavAgent(cfg, n_actions, value_heads)


def agent_meta(agent: ObjectNavAgent) -> dict:
    """What a checkpoint needs to rebuild the agent (`agent_from_meta`)."""
    from objnav_data.typed_config import to_dict

    return {"config": to_dict(agent.cfg), "n_actions": agent.n_actions, "value_heads": agent.value_heads}


def agent_from_meta(meta: dict, encoder_weights: str = "random") -> ObjectNavAgent:
    """The agent a checkpoint describes, its encoder weights left to the checkpoint's state dict."""
    from objnav_data.typed_config import from_dict

    cfg = from_dict(ModelConfig, {**meta["config"], "encoder_weights": encoder_weights})
    return make_agent(cfg, meta["n_actions"], meta["value_heads"])
