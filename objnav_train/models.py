"""The study's agents (spec section 3): encoder -> 1x1 compressors -> goal tiling -> GRU(512) -> heads.

- `rgb-resnet18`: frozen ImageNet ResNet18 (no pooling, no classifier) -> 512x7x7 -> 1x1 convs
  512->128->32 (ReLU); goal embedding (32) tiled to 32x7x7, concatenated -> 64x7x7 -> 1x1 conv to
  32x7x7 -> flatten (1568) -> GRU(512) -> linear policy (6 logits) and value head(s).
- `rgbd-resnet18`: the AllenAct baseline: the same RGB stream plus a depth stream (depth tiled to
  3 channels through the same frozen ResNet18, its own compressor); each stream concatenated with
  the goal tensor and 1x1-convolved to 32x7x7; both concatenated, 1x1 conv to 32x7x7 -> GRU.
- `cnn`: a small trainable CNN for CPU-sized runs, any frame size, to 32x7x7 -> the same goal
  tiling, a GRU and heads. Its encoder (`cnn_encoder`) is `cpu` (8x8 stride 4, 4x4 stride 2, 2x2:
  3 -> 16 -> 16 -> 32 channels by default (`cnn_widths`), 7x7 at 64x64; a third of `small`'s cost) or `small` (the first
  wave's 5x5, 3x3, 3x3 stride-2 convs, 3 -> 16 -> 32 -> 32, pooled to 7x7), its goal merge gives
  `cnn_channels` x 7 x 7 (32 by default) and its GRU is CNN_HIDDEN wide unless set; measured by
  `bench/agent_sizes.py` and `bench/train_speed.py` (README).
Value heads: one, or two (extrinsic, intrinsic) for the RND-style schemes.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import torch
from torch import nn

from objnav_data.errors import ObjnavError
from objnav_data.typed_config import check

MODELS = ("rgb-resnet18", "rgbd-resnet18", "cnn")
CNN_ENCODERS = ("cpu", "small")
PRECISIONS = ("float32", "bfloat16", "auto")
UNNAMED_PRECISION = "float32"  # what a config or checkpoint saved before `precision` existed trained in
CNN_HIDDEN = 128  # the cnn's GRU width when not set: 4x cheaper to train than 512 on 2 cores
N_GOALS = 12
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


@dataclass(frozen=True)
class ModelConfig:
    """The agent a run trains; its action count and value heads come from the env and the reward."""

    name: str = "cnn"  # rgb-resnet18 | rgbd-resnet18 | cnn
    hidden: int = 512  # GRU width (the study's; `model: cnn` in a config takes CNN_HIDDEN)
    cnn_encoder: str = "cpu"  # cnn only: cpu | small
    cnn_widths: tuple[int, int, int] = (16, 16, 32)  # cnn `cpu` encoder: its three convs' output channels
    cnn_channels: int = 32  # cnn: channels of the C x 7 x 7 tensor the GRU reads (the study's agents: 32)
    goal_dim: int = 32
    encoder_weights: str = "imagenet"  # "imagenet" (local torch cache), a file path, or "random"
    initial_stop_prob: float = 0.0  # Stop's probability at initialisation (the last action); 0: uniform
    freeze_encoder: bool = False  # cnn: the encoder does not learn (the ResNet18 trunks never do)
    # float32 | bfloat16 | auto: bfloat16 puts the encoder, the goal merge and (in the learner's sequences)
    # the GRU's input projection under bf16 autocast (weights, optimizer, the GRU's recurrence, heads and
    # losses stay float32; a one-step forward, the rollout's, runs the GRU fused in float32): on CPUs
    # with native bf16 (AVX512-BF16, AMX) the cnn learns ~20% faster (README "Training throughput on CPUs");
    # auto is bfloat16 where the CPU has it, else float32 (a run saves which it took)
    precision: str = "float32"

    NAME_FIELD: ClassVar[str] = "name"

    @classmethod
    def build(cls, **values) -> "ModelConfig":
        return model_config(**values)

    def __post_init__(self) -> None:
        check(self.name in MODELS, "name", f"unknown model {self.name!r}; known: {', '.join(MODELS)}")
        check(self.cnn_encoder in CNN_ENCODERS, "cnn_encoder",
              f"must be one of {', '.join(CNN_ENCODERS)}, got {self.cnn_encoder!r}")
        check(1 <= self.hidden <= 8192, "hidden", f"must be from 1 to 8192, got {self.hidden!r}")
        check(1 <= self.goal_dim <= 1024, "goal_dim", f"must be from 1 to 1024, got {self.goal_dim!r}")
        check(len(self.cnn_widths) == 3 and all(isinstance(w, int) and 1 <= w <= 1024 for w in self.cnn_widths),
              "cnn_widths", f"must be three channel counts from 1 to 1024, got {self.cnn_widths!r}")
        check(1 <= self.cnn_channels <= 1024, "cnn_channels", f"must be from 1 to 1024, got {self.cnn_channels!r}")
        check(0.0 <= self.initial_stop_prob < 1.0, "initial_stop_prob",
              f"must be in [0, 1), got {self.initial_stop_prob!r}")
        check(self.precision in PRECISIONS, "precision",
              f"must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")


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
        try:
            net.load_state_dict(torch.load(path, map_location="cpu", weights_only=True))
        except Exception as exc:  # not a torch file, or another network's weights: torch raises many kinds
            raise ObjnavError(f"--encoder-weights {weights}: not a ResNet18 state dict ({type(exc).__name__}); pass "
                              "a torchvision resnet18 .pth file, 'imagenet' or 'random'") from None
    trunk = nn.Sequential(*list(net.children())[:-2])
    for p in trunk.parameters():
        p.requires_grad_(False)
    return trunk.eval()


def _compressor() -> nn.Module:
    return nn.Sequential(nn.Conv2d(512, 128, 1), nn.ReLU(), nn.Conv2d(128, 32, 1), nn.ReLU())


def native_bf16() -> bool:
    """Whether torch's CPU kernels run bf16 natively here (AVX512-BF16 or AMX): elsewhere they emulate it,
    slower than float32."""
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def resolve_precision(precision: str) -> str:
    """`precision` with auto made float32 or bfloat16 for this CPU."""
    if precision == "auto":
        return "bfloat16" if native_bf16() else "float32"
    return precision


def model_config(name: str = "cnn", **given) -> ModelConfig:
    """`name`'s defaults (the cnn's GRU is CNN_HIDDEN wide), then the fields given."""
    if name == "cnn":
        given.setdefault("hidden", CNN_HIDDEN)
    return ModelConfig(name=name, **given)


class CPUCNN(nn.Module):
    """The cnn's CPU-sized encoder: a strided stem as Nature-CNN's, any frame size -> 32x7x7."""

    def __init__(self, widths: tuple[int, int, int] = (16, 16, 32)) -> None:
        super().__init__()
        a, b, c = widths
        self.out_channels = c
        self.net = nn.Sequential(nn.Conv2d(3, a, 8, stride=4, padding=2), nn.ReLU(),
                                 nn.Conv2d(a, b, 4, stride=2, padding=1), nn.ReLU(),
                                 nn.Conv2d(b, c, 2), nn.ReLU())
        self.pool = nn.AdaptiveAvgPool2d(7)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.net(x)
        return y if y.shape[-2:] == (7, 7) else self.pool(y)  # 64x64 frames give 7x7 as they are


class SmallCNN(nn.Module):
    """Trainable CNN encoder for CPU-sized runs: any frame size -> 32x7x7."""

    out_channels = 32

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
        self.bf16 = resolve_precision(cfg.precision) == "bfloat16"
        self.goal = nn.Embedding(N_GOALS, cfg.goal_dim)
        if cfg.name == "cnn":
            self.encoder = CPUCNN(cfg.cnn_widths) if cfg.cnn_encoder == "cpu" else SmallCNN()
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
        elif cfg.name == "cnn":
            self.merge = nn.Sequential(nn.Conv2d(self.encoder.out_channels + cfg.goal_dim, cfg.cnn_channels, 1),
                                       nn.ReLU())
        else:
            self.merge = nn.Sequential(nn.Conv2d(32 + cfg.goal_dim, 32, 1), nn.ReLU())
        channels = cfg.cnn_channels if cfg.name == "cnn" else 32
        self.gru = nn.GRU(channels * 7 * 7, cfg.hidden)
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
        # channels-last, converted before the permute (2x faster); the cnn in bf16 takes uint8 frames straight
        # to bf16, a copy fewer: bf16 holds 0..255 exactly and rounds v / 255 as float32's then bf16's (all 256
        # values checked: the bits autocast's cast of float32 frames gives)
        direct = self.bf16 and self.cfg.name == "cnn" and rgb.dtype == torch.uint8
        x = (rgb.to(torch.bfloat16) if direct else rgb.float()).div_(255.0).permute(0, 3, 1, 2)
        if self.cfg.name != "cnn":
            if x.shape[-2:] != (224, 224):
                x = nn.functional.interpolate(x, size=(224, 224), mode="bilinear", align_corners=False)
            x = (x - self.mean) / self.std
        return x

    def _bf16(self, like: torch.Tensor):
        """bf16 autocast on `like`'s device when `precision` is bfloat16, else a context that does nothing."""
        return torch.autocast(like.device.type, dtype=torch.bfloat16) if self.bf16 else contextlib.nullcontext()

    def features(self, rgb: torch.Tensor, depth: torch.Tensor | None = None) -> torch.Tensor:
        """The encoder's output (B, 512, 7, 7) for ResNet models, (B, cnn_widths[2], 7, 7) for the CNN
        (float32 whatever the precision: the RND predictor reads it too)."""
        with self._bf16(rgb):
            if self.cfg.name == "cnn":  # a frozen cnn builds no graph either: its parameters need no grad
                return self.encoder(self._images(rgb)).float()
            with torch.no_grad():
                return self.encoder(self._images(rgb)).float()

    def depth_features(self, depth: torch.Tensor) -> torch.Tensor:
        """The frozen encoder's output (B, 512, 7, 7) for depth tiled to 3 channels (rgbd-resnet18)."""
        d = depth.float()
        d = d.permute(0, 3, 1, 2) if d.dim() == 4 else d.unsqueeze(1)
        d = nn.functional.interpolate(d.expand(-1, 3, -1, -1) / 10.0, size=(224, 224), mode="bilinear",
                                      align_corners=False)
        with torch.no_grad(), self._bf16(d):
            return self.encoder((d - self.mean) / self.std).float()

    def embed(self, obs: dict, feats: torch.Tensor | None = None) -> torch.Tensor:
        """(B, C*49): the flattened C x 7 x 7 tensor the GRU reads (C = 32, or the cnn's `cnn_channels`;
        in bf16 under `forward`'s autocast when `precision` is bfloat16).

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

    def forward(self, obs: dict, hidden: torch.Tensor, starts: torch.Tensor, feats: torch.Tensor | None = None):
        """obs tensors shaped (T, N, ...), starts (T, N) 1.0 where an episode begins; `feats`, the
        encoder's output for the T*N frames when the caller has it already (the RND loss needs it too).

        Returns logits (T, N, A), values (T, N, heads), the last hidden state. The hidden state is
        zeroed at every episode start, step by step, so a sequence may span episodes.
        """
        t, n = starts.shape
        flat = {k: v.reshape(t * n, *v.shape[2:]) for k, v in obs.items()}
        with self._bf16(starts):  # one region: the 1x1 convs' bf16 outputs go on as they are
            x = self.embed(flat, feats).view(t, n, -1)
        hidden = hidden * (1.0 - starts[0]).view(1, n, 1)
        if t == 1 or (not self.bf16 and not bool(starts[1:].any())):  # bf16: sequences take the loop's projection
            h, hidden = self.gru(x.float(), hidden)
        else:
            h, hidden = self._gru_masked(x, hidden, starts)
        return self.policy(h), self.value(h), hidden

    def _gru_masked(self, x: torch.Tensor, hidden: torch.Tensor, starts: torch.Tensor):
        """The GRU over (T, N) steps with resets inside: the input projection of all steps in one
        matrix product, then the recurrence step by step with the state zeroed where an episode
        starts (nn.GRU's equations and weights; 2.6x faster than packing the episode segments as
        separate sequences at GRU 128, 1.8x at 512, with 15% resets, and within 3e-7 of it)."""
        t, n, _ = x.shape
        g = self.gru
        with self._bf16(x):
            gi = torch.addmm(g.bias_ih_l0, x.reshape(t * n, -1), g.weight_ih_l0.t()).view(t, n, -1).float()
        keep = (1.0 - starts).unsqueeze(-1)
        keep[0] = 1.0  # the first step's reset was applied to the carried state already
        h = hidden[0]
        out = []
        for k in range(t):
            h = h * keep[k]
            gh = torch.addmm(g.bias_hh_l0, h, g.weight_hh_l0.t())
            i_r, i_z, i_n = gi[k].chunk(3, 1)
            h_r, h_z, h_n = gh.chunk(3, 1)
            r, z = torch.sigmoid(i_r + h_r), torch.sigmoid(i_z + h_z)
            cand = torch.tanh(i_n + r * h_n)
            h = cand + z * (h - cand)
            out.append(h)
        return torch.stack(out), h[None]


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
