"""Reward schemes against the spec formulas, on hand-built step sequences."""


import pytest

from objnav_data.typed_config import ConfigError

from objnav_data.env.rewards import (BREAKDOWN_KEYS, RewardConfig, RewardInputs, env_reward, intrinsic_inputs,
                                 intrinsic_reward, reward_config, total)

N_GRID = 400


def rec(t=0, success=False, visible=False, seen=False, visits=1, new=True, d_geo=0.0, d_explored=0.0):
    return RewardInputs(t, success, visible, seen, visits, new, N_GRID, d_geo, d_explored)


def test_every_scheme_has_the_same_breakdown_keys():
    for name in ("baseline", "sparse", "explore-till-seen", "explore-till-seen-delta", "explore-till-seen-count",
                 "count-decay", "rnd", "rnd-till-seen", "ngu-till-seen"):
        b = env_reward(reward_config(name), rec())
        assert tuple(b) == BREAKDOWN_KEYS


def test_slack_every_step_and_success_only_at_successful_stop():
    c = reward_config("sparse")
    assert total(env_reward(c, rec(t=5))) == pytest.approx(-0.01)
    assert total(env_reward(c, rec(t=6, success=True, visible=True, seen=True))) == pytest.approx(9.99)
    assert env_reward(c, rec(visible=True, seen=True))["success"] == 0.0  # visible but no Stop


def test_baseline_geodesic_term():
    c = reward_config("baseline")
    b = env_reward(c, rec(d_geo=-0.25))  # moved 0.25 m closer
    assert b["geodesic"] == pytest.approx(0.25) and total(b) == pytest.approx(0.24)
    assert env_reward(c, rec(d_geo=0.25))["geodesic"] == pytest.approx(-0.25)


def test_count_bonus_falls_as_one_over_n_on_revisits():
    c = reward_config("explore-till-seen-count")
    values = [env_reward(c, rec(t=k, visits=n, new=n == 1))["explore"] for k, n in enumerate([1, 2, 3, 4])]
    assert values == pytest.approx([5 / (n * N_GRID) for n in (1, 2, 3, 4)])


def test_delta_pays_only_new_cells():
    c = reward_config("explore-till-seen-delta")
    trajectory = [(1, True), (1, True), (2, False), (1, True), (3, False)]  # (visits, new)
    got = [env_reward(c, rec(t=k, visits=v, new=n))["explore"] for k, (v, n) in enumerate(trajectory)]
    assert got == pytest.approx([5 / N_GRID, 5 / N_GRID, 0.0, 5 / N_GRID, 0.0])


def test_goal_seen_once_then_geodesic_only_after_seen():
    c = reward_config("explore-till-seen-count")
    steps = [rec(t=0, d_geo=-0.25), rec(t=1, visible=True, d_geo=-0.25), rec(t=2, visible=True, seen=True, d_geo=-0.25),
             rec(t=3, visible=False, seen=True, d_geo=0.25, visits=2, new=False),
             rec(t=4, visible=True, seen=True, success=True)]
    bs = [env_reward(c, r) for r in steps]
    assert [b["goal_seen"] for b in bs] == [0, 3.0, 0, 0, 0]
    assert [b["geodesic"] for b in bs] == pytest.approx([0, 0, 0.25, -0.25, 0])  # before seen: no geodesic term
    assert bs[0]["explore"] > 0 and all(b["explore"] == 0 for b in bs[1:])
    assert bs[4]["success"] == 10.0 and total(bs[4]) == pytest.approx(9.99)


def test_area_scheme_uses_explored_fraction():
    c = reward_config("explore-till-seen")
    assert c.r_expl == 25 and c.r_goal_seen == 3 and c.r_success == 10
    assert env_reward(c, rec(d_explored=0.04))["explore"] == pytest.approx(1.0)


def test_count_decay_red_rabbit():
    c = reward_config("count-decay")
    b = env_reward(c, rec(t=10, visits=2, new=False))
    assert total(b) == pytest.approx(-1e-4 + 0.25 * 0.98 ** 10 / 2)
    b = env_reward(c, rec(t=0, visits=1, success=True, visible=True))
    assert total(b) == pytest.approx(2.5 - 1e-4 + 0.25)


def test_rnd_hooks_gated_by_till_seen():
    for name, gated in (("rnd", False), ("rnd-till-seen", True)):
        c = reward_config(name)
        before = intrinsic_inputs(c, rec(t=3))
        after = intrinsic_inputs(c, rec(t=4, visible=True, seen=True))
        assert intrinsic_reward(c, before, 2.0) == pytest.approx(0.98 ** 3 * 2.0)
        assert intrinsic_reward(c, after, 2.0) == pytest.approx(0.0 if gated else 0.98 ** 4 * 2.0)
        assert env_reward(c, rec(t=3))["explore"] == 0.0  # nothing intrinsic in the env's part


def test_ngu_till_seen_alpha_clipped_and_gated():
    c = reward_config("ngu-till-seen")
    inputs = intrinsic_inputs(c, rec(t=2, visits=2, new=False))
    r_count = 5 / (2 * N_GRID)
    assert inputs["count_bonus"] == pytest.approx(r_count)
    assert intrinsic_reward(c, inputs, 0.3, ngu_alpha=0.2) == pytest.approx(r_count * 1.0)
    assert intrinsic_reward(c, inputs, 0.3, ngu_alpha=3.0) == pytest.approx(r_count * 3.0)
    assert intrinsic_reward(c, inputs, 0.3, ngu_alpha=9.0) == pytest.approx(r_count * 5.0)
    seen = intrinsic_inputs(c, rec(t=5, visible=True, seen=True))
    assert intrinsic_reward(c, seen, 0.3, ngu_alpha=3.0) == 0.0
    assert env_reward(c, rec(t=2, visits=2, new=False))["explore"] == 0.0  # the count part is intrinsic here


def test_coefficients_overridable_and_unknown_rejected():
    c = reward_config("explore-till-seen-count", r_expl=10.0)
    assert env_reward(c, rec())["explore"] == pytest.approx(10 / N_GRID)
    with pytest.raises(ConfigError, match="unknown reward coefficient"):
        reward_config("sparse", r_sucess=5)
    with pytest.raises(ConfigError, match="unknown reward scheme"):
        RewardConfig(scheme="dense")
