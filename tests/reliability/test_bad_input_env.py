"""Bad input of the env, second round (issue 18, rows R9-R11): the bad-input table's style,
its B-numbers continued at B50 (``tests/reliability/test_bad_input.py`` holds B1-B49).

Each row is a bug the adversarial pass found, now fixed: what the user gives, what must
happen (an error naming the parameter, or an accepted input whose behaviour ``run``
asserts), and the bug as found. docs/RELIABILITY.md ("Env, second round") lists every row
(``test_the_doc_subsection_lists_every_row``).
"""

from __future__ import annotations

import math
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from tests.reliability._helpers import REPO, SHORT, make


@dataclass(frozen=True)
class Row:
    b: int
    id: str
    given: str
    run: Callable[[], Any]
    expect: type[BaseException] | None
    names: tuple[str, ...]
    fixed: str


ROWS: list[Row] = []


def row(
    b: int, id: str, given: str, run: Callable[[], Any], expect: Any, names: Any, fixed: str
) -> None:
    ROWS.append(
        Row(b, id, given, run, expect, (names,) if isinstance(names, str) else tuple(names), fixed)
    )


ZERO = np.zeros(6, np.float32)


# ------------------------------------------------------------------ R9: usable after a refusal
def refused_first_reset_then_play() -> None:
    """Under the default ``gym.make`` wrappers, a refused first reset leaves the env usable."""
    for env_id in puma_gym_ids():
        env = gym.make(env_id, plant="analytic", trajectory=SHORT)
        with pytest.raises(ValueError, match=re.escape("options['payload']")):
            env.reset(options={"payload": -1})
        obs, _ = env.reset(seed=0)
        obs, reward, term, trunc, info = env.step(ZERO)
        assert np.all(np.isfinite(obs)) and math.isfinite(reward)
        env.close()


def refused_steps_then_play() -> None:
    """A refused first step, and a refused reset mid-episode, leave the env usable."""
    env = gym.make("Puma560Avoid-v0", plant="analytic", trajectory=SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(6, np.nan))
    env.step(ZERO)
    with pytest.raises(ValueError, match="obstacle_radius"):
        env.reset(options={"obstacle_radius": -1.0})
    env.step(ZERO)  # the episode goes on
    env.reset(seed=1)
    env.step(ZERO)


def puma_gym_ids() -> tuple[str, ...]:
    import puma_gym

    return puma_gym.ENV_IDS


R9 = (
    "gymnasium 1.4's PassiveEnvChecker (a default gym.make wrapper) marks its first reset "
    "done before the env runs it: after a refused first reset every step raised "
    "TypeError: cannot unpack non-iterable NoneType object (puma_gym/__init__.py: the ids "
    "now register with disable_env_checker=True; check_env covers them in the tests)"
)
row(
    50,
    "env2-refused-first-reset",
    "reset(options={'payload': -1}) first, then reset + step (gym.make, every id)",
    refused_first_reset_then_play,
    None,
    (),
    R9,
)
row(
    51,
    "env2-refused-step-and-reset",
    "step([nan] * 6), reset(options={'obstacle_radius': -1}) mid-episode, then step",
    refused_steps_then_play,
    None,
    (),
    "a guard, not a bug found: these refusals already left the env usable; R9 asks for "
    "'any refused reset or step', this row keeps it so",
)


# ------------------------------------------------------------------ R10: geometry in the workspace
def finite_or_refused() -> None:
    """Across centres from the base out to 1e300 m: refused naming obstacle_centre, or the
    observation and every distance are finite."""
    env = make()
    env.reset(seed=0)
    accepted = 0
    for r in (0.5, 1.0, 2.0, 2.9, 3.0, 3.1, 1e3, 1e155, 1e300):
        for direction in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0.6, 0.8, 0)):
            centre = [r * d for d in direction]
            try:
                obs, info = env.reset(options={"obstacle_centre": centre})
            except ValueError as exc:
                assert "options['obstacle_centre']" in str(exc)
                continue
            accepted += 1
            assert np.all(np.isfinite(obs)), centre
            assert all(math.isfinite(info[k]) for k in ("D2", "D3", "clearance")), centre
    assert accepted > 0


R10 = (
    "obstacle centres were unbounded: obstacle_centre=(1e155, 0, 0) or reset(options="
    "{'obstacle_centre': [1e300, 0, 0]}) was accepted and D2, D3, the clearances and their "
    "observation blocks were inf (puma_gym/envs/scenario.py:obstacle_placement_problem now "
    "refuses a centre outside the workspace cube |x|, |y|, |z| <= 3 m)"
)
row(
    52,
    "env2-centre-huge",
    "obstacle_centre=(1e155, 0, 0)",
    lambda: make(obstacle_centre=(1e155, 0, 0)),
    ValueError,
    ("obstacle_centre", "workspace"),
    R10,
)
row(
    53,
    "env2-reset-centre-huge",
    "reset(options={'obstacle_centre': [1e300, 0, 0]})",
    lambda: make().reset(options={"obstacle_centre": [1e300, 0, 0]}),
    ValueError,
    ("options['obstacle_centre']", "workspace"),
    R10,
)
row(
    54,
    "env2-offset-box-outside",
    "obstacle_centre=(2.5, 0, -0.2), obstacle_offset_range=(0.6, 0, 0)",
    lambda: make(obstacle_centre=(2.5, 0, -0.2), obstacle_offset_range=(0.6, 0, 0)),
    ValueError,
    ("obstacle_offset_range", "workspace"),
    R10,
)
row(
    55,
    "env2-centres-finite-or-refused",
    "reset(options={'obstacle_centre': c}) for |c| from 0.5 m to 1e300 m",
    finite_or_refused,
    None,
    (),
    R10,
)


# ------------------------------------------------------------------ R11: smaller
def longdouble_action() -> Any:
    env = make()
    env.reset(seed=0)
    action = np.full(6, np.longdouble("1e4000"))
    if not np.isfinite(action).all():  # pragma: no cover - a platform without extended precision
        pytest.skip("np.longdouble is float64 here: 1e4000 is inf already")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a leaked RuntimeWarning fails the row
        return env.step(action)


row(
    56,
    "env2-action-longdouble",
    "a float128 action of 1e4000 (finite, beyond float64)",
    longdouble_action,
    ValueError,
    ("action must be finite",),
    "the cast to float64 leaked two RuntimeWarning: overflow encountered in cast before the "
    "ValueError (puma_gym/envs/puma560_avoid.py:_check_action)",
)
SET_RANGE = (
    "a set was accepted as a (low, high) range, its order that of the set's iteration "
    "(puma_gym/envs/scenario.py:_check_pair now asks for a list, tuple or array)"
)
row(
    57,
    "env2-payload-range-set",
    "payload_range={1, 2}",
    lambda: make(payload_range={1, 2}),
    ValueError,
    ("payload_range", "(low, high)"),
    SET_RANGE,
)
row(
    58,
    "env2-reset-radius-range-set",
    "reset(options={'obstacle_radius_range': {0.05, 0.1}})",
    lambda: make().reset(options={"obstacle_radius_range": {0.05, 0.1}}),
    ValueError,
    ("options['obstacle_radius_range']", "(low, high)"),
    SET_RANGE,
)
row(
    59,
    "env2-batched-payload-unholdable",
    "BatchedPuma560AvoidEnv(2).reset(options={'payload': 900})",
    lambda: BatchedPuma560AvoidEnv(2, trajectory=SHORT).reset(seed=0, options={"payload": 900.0}),
    ValueError,
    ("options['payload']", "static torque"),
    "the batched env's _draw_scenario, a copy of the single env's, did not check that "
    "options['payload'] / options['payload_range'] can be held (puma_gym/envs/batched.py; "
    "both envs now draw with puma_gym/envs/scenario.py:ScenarioSampler)",
)


# ------------------------------------------------------------------ the tests
def test_rows_are_numbered_b50_to_b59_once() -> None:
    assert sorted(r.b for r in ROWS) == list(range(50, 60))
    assert len({r.id for r in ROWS}) == len(ROWS)


@pytest.mark.parametrize("r", ROWS, ids=[r.id for r in ROWS])
def test_bad_input_env(r: Row, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The row's input gets its documented behaviour and writes nothing."""
    monkeypatch.chdir(tmp_path)
    if r.expect is None:
        r.run()
    else:
        with pytest.raises(r.expect) as err:
            r.run()
        for piece in r.names:
            assert piece in str(err.value), f"error message does not contain {piece!r}: {err.value}"
    assert not list(tmp_path.iterdir()), "partial output written"


def test_the_doc_subsection_lists_every_row() -> None:
    doc = (REPO / "docs" / "RELIABILITY.md").read_text()
    start = doc.index("### Env, second round")
    section = doc[start : doc.index("\n## ", start) if "\n## " in doc[start:] else len(doc)]
    for r in ROWS:
        assert f"| B{r.b} | `{r.id}` |" in section, f"row B{r.b} {r.id} missing from the doc"
