"""The study's reward schemes (spec section 5) as pure functions of a step record and a config.

Every step yields a total and a breakdown with the same keys for every scheme:
`slack, success, geodesic, explore, goal_seen, intrinsic`. The environment fills
`RewardInputs` and calls `env_reward`; nothing here touches a simulator.

Schemes (`RewardConfig.scheme`):
- `baseline`: slack + S * r_success - w_geo * d_geo.
- `sparse`: slack + S * r_success.
- `explore-till-seen` (area), `explore-till-seen-delta`, `explore-till-seen-count`: slack plus,
  until the goal is first seen, an exploration term (area: r_expl * d(%explored); delta:
  r_expl * (v_t - v_{t-1}) / n_grid; count: r_expl / (N(x) * n_grid)); r_goal_seen on the first
  step the target is visible; after that -d_geo. Success pays S * r_success whenever it happens.
- `count-decay` (Red-Rabbit): 2.5 * S - 1e-4 + 0.25 * d**t / N(x).
- `rnd`, `rnd-till-seen`, `ngu-till-seen`: the extrinsic part here (sparse for the RND pair;
  ExploreTillSeen-count's slack, goal-seen, geodesic and success for NGU), the intrinsic part
  from the learner's RND prediction error through the one hook `intrinsic_reward`.

`t` is the step index within the episode (0 for the first action), `N(x)` the visits of the
current cell this episode counting this step, `d_geo` the change of geodesic distance to the
nearest target over the step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import ClassVar

from objnav_data.typed_config import check

SCHEMES = ("baseline", "sparse", "explore-till-seen", "explore-till-seen-delta", "explore-till-seen-count",
           "count-decay", "rnd", "rnd-till-seen", "ngu-till-seen")
BREAKDOWN_KEYS = ("slack", "success", "geodesic", "explore", "goal_seen", "intrinsic")
_ZEROS = dict.fromkeys(BREAKDOWN_KEYS, 0.0)


def zero_breakdown() -> dict[str, float]:
    """A breakdown of nothing earned (a reset's), a new dict each time."""
    return _ZEROS.copy()


@dataclass(frozen=True)
class RewardConfig:
    """One scheme and its coefficients; `reward_config(name)` gives the study's defaults."""

    scheme: str = "sparse"
    r_slack: float = -0.01
    r_success: float = 10.0
    w_geo: float = 1.0  # baseline's geodesic weight (the till-seen schemes use 1 after seen)
    r_expl: float = 5.0
    r_goal_seen: float = 3.0
    decay: float = 0.98  # d in d**t (count-decay, RND)
    decay_success: float = 2.5  # count-decay's success reward
    decay_slack: float = -1e-4
    decay_count: float = 0.25
    ngu_alpha_min: float = 1.0
    ngu_alpha_max: float = 5.0

    NAME_FIELD: ClassVar[str] = "scheme"  # `reward: sparse` in YAML; a new scheme takes its own defaults

    def __post_init__(self) -> None:
        check(self.scheme in SCHEMES, "scheme", f"unknown reward scheme {self.scheme!r}; known: {', '.join(SCHEMES)}")
        check(0.0 < self.decay <= 1.0, "decay", f"must be in (0, 1], got {self.decay!r}")
        check(0.0 < self.ngu_alpha_min <= self.ngu_alpha_max, "ngu_alpha_min",
              f"must be positive and at most ngu_alpha_max ({self.ngu_alpha_max!r}), got {self.ngu_alpha_min!r}")

    @classmethod
    def build(cls, scheme: str = "sparse", **coefficients: float) -> "RewardConfig":
        """The scheme's study coefficients, with those given replacing them (the config loader's way in)."""
        return reward_config(scheme, **coefficients)

    @property
    def needs_geodesic(self) -> bool:
        return self.scheme in ("baseline", "explore-till-seen", "explore-till-seen-delta",
                               "explore-till-seen-count", "ngu-till-seen")

    @property
    def needs_explored_area(self) -> bool:
        return self.scheme == "explore-till-seen"

    @property
    def intrinsic(self) -> bool:
        return self.scheme in ("rnd", "rnd-till-seen", "ngu-till-seen")


_DEFAULTS = {
    "explore-till-seen": {"r_expl": 25.0, "r_goal_seen": 3.0, "r_success": 10.0},
}


def reward_config(name: str, **overrides: float) -> RewardConfig:
    """The study's default coefficients for scheme `name`, with overrides by field name."""
    known = {f.name for f in fields(RewardConfig)} - {"scheme"}
    unknown = sorted(set(overrides) - known)
    check(not unknown, unknown[0] if unknown else "", f"unknown reward coefficient; known: {', '.join(sorted(known))}")
    check(name in SCHEMES, "scheme", f"unknown reward scheme {name!r}; known: {', '.join(SCHEMES)}")
    return replace(RewardConfig(scheme=name), **{**_DEFAULTS.get(name, {}), **overrides})


@dataclass(slots=True)
class RewardInputs:
    """What one step did, as the reward schemes need it. Read-only by convention (not frozen: a
    frozen dataclass's constructor sets each field through object.__setattr__, every env step)."""

    t: int  # step index within the episode, 0 for the first action
    success: bool  # Stop issued with the target visible
    target_visible: bool  # after the step
    seen_before: bool  # the target was visible at some earlier step of this episode
    cell_visits: int  # N(x): visits of the current cell this episode, this step included
    new_cell: bool  # the current cell had not been visited before this step
    n_grid: int
    d_geo: float = 0.0  # geodesic distance after minus before (0 where not measured)
    d_explored: float = 0.0  # change of the explored floor fraction (area scheme)


def _explore_term(c: RewardConfig, r: RewardInputs) -> float:
    match c.scheme:
        case "explore-till-seen":
            return c.r_expl * r.d_explored
        case "explore-till-seen-delta":
            return c.r_expl * (1.0 if r.new_cell else 0.0) / r.n_grid
        case "explore-till-seen-count" | "ngu-till-seen":
            return c.r_expl / (r.cell_visits * r.n_grid)
    return 0.0


def env_reward(c: RewardConfig, r: RewardInputs) -> dict[str, float]:
    """The breakdown of the environment's part of the reward; `total(b)` sums it."""
    b = _ZEROS.copy()
    match c.scheme:
        case "baseline":
            b["slack"] = c.r_slack
            b["success"] = c.r_success * r.success
            b["geodesic"] = -c.w_geo * r.d_geo
        case "sparse" | "rnd" | "rnd-till-seen":
            b["slack"] = c.r_slack
            b["success"] = c.r_success * r.success
        case "count-decay":
            b["slack"] = c.decay_slack
            b["success"] = c.decay_success * r.success
            b["explore"] = c.decay_count * c.decay ** r.t / r.cell_visits
        case _:  # the ExploreTillSeen family and NGUTillSeen
            b["slack"] = c.r_slack
            b["success"] = c.r_success * r.success
            first_seen = r.target_visible and not r.seen_before
            if first_seen:
                b["goal_seen"] = c.r_goal_seen
            elif r.seen_before:
                b["geodesic"] = -r.d_geo
            elif c.scheme != "ngu-till-seen":  # NGU's exploration term is intrinsic
                b["explore"] = _explore_term(c, r)
    return b


def intrinsic_inputs(c: RewardConfig, r: RewardInputs) -> dict[str, float]:
    """What the learner's hook needs from the env: the till-seen gate, d**t and the count bonus."""
    gate = 1.0
    if c.scheme in ("rnd-till-seen", "ngu-till-seen"):
        gate = 0.0 if (r.seen_before or r.target_visible) else 1.0
    count = c.r_expl / (r.cell_visits * r.n_grid) if c.scheme == "ngu-till-seen" else 0.0
    return {"gate": gate, "decay": c.decay ** r.t, "count_bonus": count}


def intrinsic_reward(c: RewardConfig, inputs: dict[str, float], rnd_error: float, ngu_alpha: float = 1.0) -> float:
    """The hook: the intrinsic reward of a step from the learner's RND prediction error.

    rnd: d**t * err. rnd-till-seen: the same while the goal has not been seen. ngu-till-seen:
    r_count * clip(alpha, alpha_min, alpha_max) while not seen, alpha = 1 + (err - mu) / sigma
    computed by the learner from its running statistics. The learner normalises RND rewards by
    the running std of discounted intrinsic returns; that is its business, not the env's.
    """
    match c.scheme:
        case "rnd" | "rnd-till-seen":
            return inputs["gate"] * inputs["decay"] * float(rnd_error)
        case "ngu-till-seen":
            alpha = min(max(float(ngu_alpha), c.ngu_alpha_min), c.ngu_alpha_max)
            return inputs["gate"] * inputs["count_bonus"] * alpha
    return 0.0


def total(breakdown: dict[str, float]) -> float:
    return float(math.fsum(breakdown.values()))
