"""``scenario_pool``: one entry drawn per episode, applied as reset options.

Checked: the entry's values reach the episode (obstacle, payload, mismatch in ``info``;
the plant's payload); the single env, the batched env and ``gym.make_vec`` draw the same
entries for the same seeds (the pick is the generator's first draw); explicit reset
options override the entry; without a pool nothing changes (same generator stream as
before: a pool of None leaves the draws of the randomised config untouched); bad entries
are refused at construction with the entry and key named.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils import seeding

from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.envs.config import EnvConfig
from puma_gym.envs.puma560_avoid import Puma560AvoidEnv
from puma_gym.envs.scenario import POOL_MAX_SIZE, ScenarioSampler
from puma_gym.robot import params
from puma_gym.robot.kinematics import joint_origins
from puma_gym.task.obstacle import Obstacle, capsule_clearance
from tests.envs._helpers import SHORT

C0 = np.asarray(params.OBSTACLE_CENTRE, dtype=np.float64)
POOL: list[dict[str, Any]] = [
    {"obstacle_centre": (C0 + [0.03, 0.0, 0.0]).tolist(), "payload": 200.0},
    {"obstacle_radius": 0.08, "mismatch": {"mass": 1.1, "friction": 0.9}},
    {"obstacle_centre": (C0 + [0.0, -0.04, 0.02]).tolist(), "obstacle_radius": 0.12,
     "mismatch": 0.2},
    {"payload": 120.0, "mismatch": {"payload": 1.3}},
]


def _key(info: dict[str, Any], i: int | None = None) -> tuple[Any, ...]:
    """The scenario an info reports (env i of a vector info)."""
    pick = (lambda v: np.asarray(v)) if i is None else (lambda v: np.asarray(v)[i])
    return (
        tuple(np.round(pick(info["obstacle_centre"]), 12).tolist()),
        round(float(pick(info["obstacle_radius"])), 12),
        round(float(pick(info["payload"])), 12),
        tuple(round(float(pick(info["mismatch"][k])), 12) for k in ("mass", "friction", "payload")),
    )


def _expected(entry: dict[str, Any]) -> tuple[tuple[float, ...], float, float]:
    centre = tuple(np.round(entry.get("obstacle_centre", C0), 12).tolist())
    return centre, entry.get("obstacle_radius", params.OBSTACLE_RADIUS), entry.get("payload", 250.0)


def test_each_entry_s_values_reach_the_episode() -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=SHORT, payload=250.0, scenario_pool=POOL)
    seen: set[int] = set()
    for seed in range(40):
        _, info = env.reset(seed=seed)
        matches = [
            j for j, e in enumerate(POOL)
            if _expected(e) == _key(info)[:3]
        ]
        assert len(matches) == 1, (seed, _key(info))
        j = matches[0]
        seen.add(j)
        entry = POOL[j]
        mm = info["mismatch"]
        if isinstance(entry.get("mismatch"), dict):
            for k in ("mass", "friction", "payload"):
                assert mm[k] == entry["mismatch"].get(k, 1.0)
        elif "mismatch" in entry:  # a range r: factors drawn in [1 - r, 1 + r], not all 1
            vals = np.array(list(mm.values()))
            assert np.all(np.abs(vals - 1.0) <= 0.2) and np.any(vals != 1.0)
        else:
            assert set(mm.values()) == {1.0}
        # the plant holds the entry's payload times its payload factor
        assert env._plant.payload == pytest.approx(info["payload"] * mm["payload"], rel=1e-15)
    assert seen == set(range(len(POOL)))  # uniform over 4 entries: 40 draws hit all


def test_explicit_options_override_the_entry() -> None:
    env = Puma560AvoidEnv(plant="analytic", trajectory=SHORT, scenario_pool=POOL)
    for seed in range(8):
        _, info = env.reset(seed=seed, options={"payload": 111.0, "obstacle_radius": 0.05})
        assert info["payload"] == 111.0 and info["obstacle_radius"] == 0.05


def _single_keys(seeds: list[int], episodes: int, **kw: Any) -> list[list[tuple[Any, ...]]]:
    out = []
    for s in seeds:
        env = Puma560AvoidEnv(plant="analytic", trajectory=SHORT, **kw)
        _, info = env.reset(seed=s)
        keys = [_key(info)]
        for _ in range(episodes - 1):
            _, info = env.reset()
            keys.append(_key(info))
        out.append(keys)
    return out


@pytest.mark.parametrize("extra", [{}, {"mismatch": 0.1, "payload_range": (150.0, 250.0)}])
def test_single_batched_and_make_vec_draw_the_same_scenarios(extra: dict[str, Any]) -> None:
    kw: dict[str, Any] = {"scenario_pool": POOL, **extra}
    n, seed, episodes = 5, 17, 3
    want = _single_keys([seed + i for i in range(n)], episodes, **kw)
    for make in (
        lambda: BatchedPuma560AvoidEnv(n, trajectory=SHORT, **kw),
        lambda: gym.make_vec("Puma560Avoid-v0", num_envs=n, plant="analytic",
                             trajectory=SHORT, **kw),
    ):
        venv = make()
        assert isinstance(venv, BatchedPuma560AvoidEnv)
        _, info = venv.reset(seed=seed)
        got = [[_key(info, i)] for i in range(n)]
        for _ in range(episodes - 1):
            _, info = venv.reset()
            for i in range(n):
                got[i].append(_key(info, i))
        assert got == want


def test_the_pick_is_the_first_draw_and_no_pool_changes_nothing() -> None:
    base = EnvConfig(plant="analytic", trajectory=SHORT, mismatch=0.2,
                     obstacle_offset_range=(0.02, 0.02, 0.02))
    pooled = EnvConfig(plant="analytic", trajectory=SHORT, mismatch=0.2,
                       obstacle_offset_range=(0.02, 0.02, 0.02),
                       scenario_pool=[{"payload": 250.0}, {"payload": 200.0}])
    assert base.scenario_pool is None
    rng_a, _ = seeding.np_random(3)
    rng_b, _ = seeding.np_random(3)
    rng_a.integers(2)  # the pool's pick: after it, the same draws as without a pool
    a = ScenarioSampler(base).draw(rng_a, None)
    b = ScenarioSampler(pooled).draw(rng_b, None)
    assert rng_a.random() == rng_b.random()  # and the streams stay in step
    np.testing.assert_array_equal(a.centre, b.centre)
    assert a.mismatch == b.mismatch
    rng_c, _ = seeding.np_random(3)
    pick = int(rng_c.integers(2))
    rng_d, _ = seeding.np_random(3)
    assert ScenarioSampler(pooled).draw(rng_d, None).payload == (250.0, 200.0)[pick]


BAD: list[tuple[Any, str]] = [
    ("not a list", "scenario_pool must be None or a sequence"),
    ({"payload": 1.0}, "scenario_pool must be None or a sequence"),
    ([], "1 to 10000 entries"),
    ([{"payload": 250.0}, 3], r"scenario_pool\[1\] must be a dict"),
    ([{"payload_range": (1, 2)}], r"scenario_pool\[0\] has unknown keys \['payload_range'\]"),
    ([{"obstacle_centr": [0, 0, 0]}], "did you mean 'obstacle_centre'"),
    ([{"obstacle_centre": [0.1, 0.2]}], r"scenario_pool\[0\]\['obstacle_centre'\] must be 3"),
    ([{"obstacle_centre": [0.0, 0.0, 0.0]}], r"scenario_pool\[0\]\['obstacle_centre'\].*base"),
    ([{"obstacle_radius": 0.0}], r"scenario_pool\[0\]\['obstacle_radius'\] must be"),
    ([{"obstacle_radius": 0.9}], r"scenario_pool\[0\]\['obstacle_radius'\]"),
    ([{"payload": -1.0}], r"scenario_pool\[0\]\['payload'\]"),
    ([{"payload": 1000.0}], r"scenario_pool\[0\]\['payload'\]: holding 1000.0 N"),
    ([{"mismatch": 0.7}], r"scenario_pool\[0\]\['mismatch'\] must be"),
    ([{"mismatch": {"mas": 1.0}}], r"scenario_pool\[0\]\['mismatch'\] has unknown keys"),
    ([{"mismatch": {"mass": 20.0}}], r"scenario_pool\[0\]\['mismatch'\]\['mass'\]"),
]


@pytest.mark.parametrize(("pool", "match"), BAD)
def test_bad_entries_are_refused_naming_the_entry_and_key(pool: Any, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        EnvConfig(plant="analytic", trajectory=SHORT, scenario_pool=pool)


def test_an_obstacle_touching_the_arm_at_the_start_is_refused() -> None:
    q0 = EnvConfig(plant="analytic", trajectory=SHORT).q0
    o = joint_origins(q0)
    mid = 0.5 * (o[2] + o[3])  # the middle of link 2 (O2 -> O3, about vertical here)
    out = np.array([mid[0], mid[1], 0.0]) / np.hypot(mid[0], mid[1])
    p = mid + 0.1 * out  # 0.1 m radially outward: outside the base column
    entry = {"obstacle_centre": p.tolist(), "obstacle_radius": 0.05}
    assert min(capsule_clearance(q0, Obstacle(p, 0.05)).values()) < 0.0  # the premise
    with pytest.raises(ValueError, match=r"scenario_pool\[1\]\['obstacle_centre'\].*intersect link"):
        EnvConfig(plant="analytic", trajectory=SHORT, scenario_pool=[{"payload": 250.0}, entry])
    # the same centre with a small enough radius is placeable
    EnvConfig(plant="analytic", trajectory=SHORT,
              scenario_pool=[{**entry, "obstacle_radius": 0.005}])


def test_the_pool_size_is_capped() -> None:
    with pytest.raises(ValueError, match="1 to 10000 entries"):
        EnvConfig(plant="analytic", trajectory=SHORT,
                  scenario_pool=[{"payload": 250.0}] * (POOL_MAX_SIZE + 1))
