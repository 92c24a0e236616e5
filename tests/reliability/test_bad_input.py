"""Bad input everywhere a user can reach (issue 8, part 1).

One table, :data:`CASES`, one row per bad input: env kwargs, actions, ``reset(options=...)``,
trajectory files, scenario files, controller gains, CLI arguments and model files. Every
row says what the user gives and what must happen: an error of a given type whose message
names the parameter and what is allowed (``names``), and no partial output (nothing
written in the working directory nor in the results folder). A few rows are accepted
inputs with a defined behaviour (clipping, a safe loader ignoring pickled code); their
``run`` asserts it.

Rows whose behaviour is wrong today carry ``bug="<what, file:function>"`` and run as
``xfail(strict=True)``: the owner fixes the code, then renames ``bug=`` to ``fixed=`` (the
row then runs as a plain test, and the doc table keeps the bug's B-number and text).

docs/RELIABILITY.md reproduces this table (``test_the_doc_table_lists_every_case``).
"""

from __future__ import annotations

import base64
import contextlib
import functools
import io
import json
import math
import pickle
import re
import shutil
import tempfile
import warnings
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from gymnasium import error as gym_error

from puma_gym.robot.params import TORQUE_LIMITS
from tests.reliability._helpers import REPO, SHORT, files_under, make

# =========================================================================================
# The table
# =========================================================================================


@dataclass(frozen=True)
class Case:
    id: str
    surface: str
    given: str
    run: Callable[[Path], Any]
    expect: type[BaseException] | tuple[type[BaseException], ...] | None
    names: tuple[str, ...] = ()
    bug: str | None = None
    fixed: str | None = None  # the bug this row found, now fixed (keeps its B-number)


CASES: list[Case] = []


def case(
    id: str,
    surface: str,
    given: str,
    run: Callable[[Path], Any],
    expect: Any = ValueError,
    names: tuple[str, ...] | str = (),
    bug: str | None = None,
    fixed: str | None = None,
) -> None:
    if isinstance(names, str):
        names = (names,)
    CASES.append(Case(id, surface, given, run, expect, tuple(names), bug, fixed))


def inputs(tmp: Path) -> Path:
    """Folder for the files a case gives as input (exempt from the no-output check)."""
    d = tmp / "in"
    d.mkdir(exist_ok=True)
    return d


# ----------------------------------------------------------------------------- env kwargs
ENV = "env kwargs"
SM = "Puma560AvoidSelfMotion-v0"


def env_kw(**kw: Any) -> Callable[[Path], Any]:
    return lambda _tmp: make(**kw)


def sm_kw(**kw: Any) -> Callable[[Path], Any]:
    return lambda _tmp: make(SM, **kw)


BOOL_TOOL = (
    "puma_gym/robot/params.py:validate_tool_length accepts bool (True -> 1.0 m); the env "
    "then fails naming 'payload' (static torque), not tool_length"
)
STR_PAYLOAD = (
    "puma_gym/envs/puma560_avoid.py:_check_payload (via puma_gym/plant/base.py:"
    "validate_payload) float()s any value: a string '300' or True is accepted as a payload"
)

case("env-unknown-key", ENV, "foo=1", env_kw(foo=1), names=("'foo'", "allowed"))
case("env-typo-key", ENV, "obstacle_center=(...)", env_kw(obstacle_center=(0, 0, 0)),
     names=("'obstacle_center'", "did you mean 'obstacle_centre'"))
case("env-plant-type", ENV, "plant=3", env_kw(plant=3), names=("plant", "mujoco", "analytic"))
case("env-plant-value", ENV, "plant='bullet'", env_kw(plant="bullet"), names=("plant", "mujoco"))
case("env-observation-dtype", ENV, "observation_dtype='float16'",
     env_kw(observation_dtype="float16"), names=("observation_dtype", "float32"))
case("env-step-kernel-str", ENV, "step_kernel='yes'", env_kw(step_kernel="yes"),
     names=("step_kernel", "True or False"))
case("env-task-typo", ENV, "task='thesiss'", env_kw(task="thesiss"),
     names=("task", "did you mean 'thesis'"))
case("env-tool-str", ENV, "tool_length='a'", env_kw(tool_length="a"), names=("tool_length", "[0, 1]"))
case("env-tool-negative", ENV, "tool_length=-0.1", env_kw(tool_length=-0.1), names="tool_length")
case("env-tool-nan", ENV, "tool_length=nan", env_kw(tool_length=math.nan), names="tool_length")
case("env-tool-mm", ENV, "tool_length=56.25 (mm, not m)", env_kw(tool_length=56.25),
     names=("tool_length", "[0, 1]"))
case("env-tool-bool", ENV, "tool_length=True", env_kw(tool_length=True), names="tool_length must",
     fixed=BOOL_TOOL)
case("env-action-mode", ENV, "action_mode='velocity'", env_kw(action_mode="velocity"),
     names=("action_mode", "torque", "self_motion"))
case("env-base-controller", ENV, "base_controller='pid'", env_kw(base_controller="pid"),
     names=("base_controller", "smc_mdi1"))
case("env-avoidance-in-torque-mode", ENV, "avoidance='repulsive_forces' (torque mode)",
     env_kw(avoidance="repulsive_forces"), names=("avoidance", "self_motion"))
case("env-avoidance-typo", ENV, "avoidance='repulsive_velocit' (self-motion)",
     sm_kw(avoidance="repulsive_velocit"), names=("avoidance", "did you mean 'repulsive_velocity'"))
case("env-reference-mode", ENV, "reference_mode='ik'", sm_kw(reference_mode="ik"),
     names=("reference_mode", "clik"))
case("env-controller-params-type", ENV, "controller_params=[1]", sm_kw(controller_params=[1]),
     names="controller_params")
case("env-controller-params-key", ENV, "controller_params={'zzz': 1}",
     sm_kw(controller_params={"zzz": 1}), names=("zzz", "allowed"))
case("env-controller-params-in-torque-mode", ENV, "controller_params={...} (torque mode)",
     env_kw(controller_params={"K": 1.0}), names=("controller_params", "baselines.make"))
case("env-avoidance-params-key", ENV, "avoidance_params={'zzz': 1}",
     sm_kw(avoidance="repulsive_velocity", avoidance_params={"zzz": 1}), names=("zzz", "allowed"))
case("env-self-motion-scale-range", ENV, "self_motion_scale=-1", sm_kw(self_motion_scale=-1),
     names=("self_motion_scale", "[0.0, 10.0]"))
case("env-self-motion-scale-str", ENV, "self_motion_scale='fast'",
     sm_kw(self_motion_scale="fast"), names="self_motion_scale")
case("env-payload-negative", ENV, "payload=-1", env_kw(payload=-1), names=("payload", "[0, 1000]"))
case("env-payload-huge", ENV, "payload=2000", env_kw(payload=2000), names=("payload", "[0, 1000]"))
case("env-payload-unholdable", ENV, "payload=900 (beyond the static torque limits)",
     env_kw(payload=900), names=("payload", "static torque", "limit"))
case("env-payload-str", ENV, "payload='300'", env_kw(payload="300"), names="payload",
     fixed=STR_PAYLOAD)
case("env-payload-bool", ENV, "payload=True", env_kw(payload=True), names="payload",
     fixed=STR_PAYLOAD)
case("env-payload-range-order", ENV, "payload_range=(300, 100)",
     env_kw(payload_range=(300, 100)), names=("payload_range", "low <= high"))
case("env-payload-range-scalar", ENV, "payload_range=5", env_kw(payload_range=5),
     names=("payload_range", "(low, high)"))
case("env-payload-range-bounds", ENV, "payload_range=(0, 5000)",
     env_kw(payload_range=(0, 5000)), names=("payload_range", "[0, 1000]"))
case("env-obstacle-shape", ENV, "obstacle_centre=(1, 2)", env_kw(obstacle_centre=(1, 2)),
     names=("obstacle_centre", "3 finite numbers"))
case("env-obstacle-str", ENV, "obstacle_centre='abc'", env_kw(obstacle_centre="abc"),
     names="obstacle_centre")
case("env-obstacle-nan", ENV, "obstacle_centre=(nan, 0, 0)",
     env_kw(obstacle_centre=(math.nan, 0, 0)), names=("obstacle_centre", "finite"))
case("env-obstacle-in-base", ENV, "obstacle_centre=(0, 0, 0)", env_kw(obstacle_centre=(0, 0, 0)),
     names=("obstacle_centre", "inside the robot base"))
case("env-obstacle-mm", ENV, "obstacle_centre=(-250, -500, -400) (mm)",
     env_kw(obstacle_centre=(-250, -500, -400)), names=("obstacle_centre", "floor"))
def obstacle_on_the_forearm(_tmp: Path) -> Any:
    """A 2 cm sphere centred on the forearm (link 3) of the start posture, clear of the base."""
    from puma_gym.envs.puma560_avoid import obstacle_placement_problem, start_configuration
    from puma_gym.robot.kinematics import joint_origins

    o = joint_origins(start_configuration(SHORT, 0.05625), 0.05625)
    for s in np.linspace(1.0, 0.0, 21):
        centre = o[3] + s * (o[4] - o[3])
        if obstacle_placement_problem(centre, 0.02) is None:
            return make(obstacle_centre=tuple(centre), obstacle_radius=0.02)
    raise AssertionError("no point of the forearm is clear of the base")  # pragma: no cover


case("env-obstacle-on-link", ENV, "obstacle_centre on the forearm of the start posture",
     obstacle_on_the_forearm, names=("obstacle_centre", "intersect link"))
case("env-radius-zero", ENV, "obstacle_radius=0", env_kw(obstacle_radius=0),
     names=("obstacle_radius", "[0.001, 1.0]"))
case("env-radius-none", ENV, "obstacle_radius=None", env_kw(obstacle_radius=None),
     names="obstacle_radius")
case("env-offset-negative", ENV, "obstacle_offset_range=(-0.1, 0, 0)",
     env_kw(obstacle_offset_range=(-0.1, 0, 0)), names=("obstacle_offset_range", "[0, 1]"))
case("env-offset-reaches-base", ENV, "obstacle_offset_range=(1, 1, 1)",
     env_kw(obstacle_offset_range=(1, 1, 1)), names=("obstacle_offset_range", "robot base"))
case("env-mismatch-range", ENV, "mismatch=0.6", env_kw(mismatch=0.6),
     names=("mismatch", "[0.0, 0.5]"))
case("env-mismatch-dict", ENV, "mismatch={'mass': 1.2}", env_kw(mismatch={"mass": 1.2}),
     names="mismatch")
case("env-dt-zero", ENV, "control_dt=0", env_kw(control_dt=0), names=("control_dt", "(0, 0.1]"))
case("env-dt-huge", ENV, "control_dt=1.0", env_kw(control_dt=1.0), names=("control_dt", "(0, 0.1]"))
case("env-dt-str", ENV, "control_dt='1ms'", env_kw(control_dt="1ms"), names="control_dt")
case("env-dt-bool", ENV, "control_dt=True", env_kw(control_dt=True), names="control_dt")
case("env-repeat-zero", ENV, "action_repeat=0", env_kw(action_repeat=0),
     names=("action_repeat", "[1, 1000]"))
case("env-repeat-float", ENV, "action_repeat=2.5", env_kw(action_repeat=2.5),
     names=("action_repeat", "integer"))
case("env-trajectory-type", ENV, "trajectory=5", env_kw(trajectory=5),
     names=("trajectory", "Trajectory"))
case("env-trajectory-dict", ENV, "trajectory={...} (a dict, not a file)",
     env_kw(trajectory=SHORT.to_dict()), names=("trajectory", "path"))
case("env-ik-branch", ENV, "ik_branch='zzz'", env_kw(ik_branch="zzz"),
     names=("ik_branch", "(l|r)(u|d)(n|f)"))
case("env-reward-weights-type", ENV, "reward_weights=[1]", env_kw(reward_weights=[1]),
     names=("reward_weights", "dict"))
case("env-reward-weights-key", ENV, "reward_weights={'trackin': 1}",
     env_kw(reward_weights={"trackin": 1}), names=("reward_weights", "did you mean 'tracking'"))
case("env-reward-weights-negative", ENV, "reward_weights={'tracking': -1}",
     env_kw(reward_weights={"tracking": -1}), names="reward_weights['tracking']")
case("env-render-mode", ENV, "render_mode='rgb'", env_kw(render_mode="rgb"),
     names=("render_mode", "rgb_array"))
case("env-width-zero", ENV, "width=0", env_kw(width=0), names=("width", "[16, 4096]"))
case("env-width-float", ENV, "width=100.0", env_kw(width=100.0), names=("width", "integer"))
case("env-height-str", ENV, "height='480'", env_kw(height="480"), names="height")


# ----------------------------------------------------------------------------- actions
ACT = "actions"
GymError = gym_error.Error  # gymnasium's own errors (OrderEnforcing, seeding)


def step_with(action: Any, env_id: str = "Puma560Avoid-v0") -> Callable[[Path], Any]:
    def run(_tmp: Path) -> Any:
        env = make(env_id)
        env.reset(seed=0)
        return env.step(action)

    return run


def step_without_reset(_tmp: Path) -> None:
    make().step(np.zeros(6, np.float32))


def step_after_end(_tmp: Path) -> None:
    env = make(action_repeat=1000)
    env.reset(seed=0)
    _, _, term, trunc, _ = env.step(np.zeros(6, np.float32))
    assert term or trunc  # the arm falls, or the 0.2 s end, within 1000 inner steps
    env.step(np.zeros(6, np.float32))


def clipped_action(_tmp: Path) -> None:
    env = make()
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([5.0, -1e300, 0, 0, 0, 0]))
    assert info["action_clipped"] is True
    np.testing.assert_array_equal(info["tau_cmd"][:2], [TORQUE_LIMITS[0], -TORQUE_LIMITS[1]])
    _, _, _, _, info = env.step(np.array([0.5, 0, 0, 0, 0, 0], dtype=np.float16))
    assert info["action_clipped"] is False


case("act-shape-5", ACT, "shape (5,)", step_with(np.zeros(5)), names=("action", "shape (6,)"))
case("act-shape-1x6", ACT, "shape (1, 6)", step_with(np.zeros((1, 6))),
     names=("action", "shape (6,)"))
case("act-scalar", ACT, "0.0", step_with(0.0), names=("action", "shape (6,)"))
case("act-none", ACT, "None", step_with(None), names=("action", "shape (6,)"))
case("act-str", ACT, "['a'] * 6", step_with(["a"] * 6), names=("action", "dtype"))
case("act-object", ACT, "object array", step_with(np.array([None] * 6)), names=("action", "dtype"))
case("act-complex", ACT, "complex128", step_with(np.zeros(6, complex)), names=("action", "dtype"))
case("act-bool", ACT, "bool array", step_with(np.zeros(6, bool)), names=("action", "dtype"))
case("act-nan", ACT, "NaN entry", step_with(np.array([np.nan, 0, 0, 0, 0, 0])),
     names=("action", "finite"))
case("act-inf", ACT, "inf entry", step_with(np.array([np.inf, 0, 0, 0, 0, 0])),
     names=("action", "finite"))
case("act-self-motion-neg-inf", ACT, "-inf entry (self-motion mode)",
     step_with(np.array([0, 0, 0, 0, 0, -np.inf]), SM), names=("action", "finite"))
case("act-out-of-range", ACT, "[5, -1e300, 0, ...] and float16: clipped, flagged",
     clipped_action, expect=None)
case("act-before-reset", ACT, "step() before reset()", step_without_reset, GymError,
     names="reset")
case("act-after-end", ACT, "step() after the episode ended", step_after_end, RuntimeError,
     names="reset")


# ----------------------------------------------------------------------------- reset options
RESET = "reset options"


def reset_with(seed: Any = 0, **options: Any) -> Callable[[Path], Any]:
    def run(_tmp: Path) -> Any:
        return make().reset(seed=seed, options=options if options else None)

    return run


def reset_options_list(_tmp: Path) -> Any:
    return make().reset(options=[1])  # type: ignore[arg-type]


case("reset-options-type", RESET, "options=[1]", reset_options_list, names=("options", "dict"))
case("reset-unknown-key", RESET, "{'payload_rnage': ...}",
     reset_with(payload_rnage=(1, 2)), names=("payload_rnage", "did you mean 'payload_range'"))
case("reset-payload-negative", RESET, "{'payload': -1}", reset_with(payload=-1),
     names=("options['payload']", "[0, 1000]"))
case("reset-payload-str", RESET, "{'payload': 'x'}", reset_with(payload="x"),
     names="options['payload']")
case("reset-payload-unholdable", RESET, "{'payload': 1000} (beyond the static torque limits)",
     reset_with(payload=1000), names=("options['payload']", "static torque"),
     fixed="puma_gym/envs/puma560_avoid.py:Puma560AvoidEnv.reset does not check options['payload'] "
     "(nor options['payload_range']) against the static torque limits that __init__ enforces "
     "for payload=...: the arm cannot hold 1000 N and the episode ends on tracking after 35 steps")
case("reset-payload-bool", RESET, "{'payload': True}", reset_with(payload=True),
     names=("options['payload']", "[0, 1000]"))
case("reset-payload-range-unholdable", RESET, "{'payload_range': (0, 1000)} (beyond the static "
     "torque limits)", reset_with(payload_range=(0, 1000)),
     names=("options['payload_range']", "static torque"))
case("reset-centre-shape", RESET, "{'obstacle_centre': (0, 0)}", reset_with(obstacle_centre=(0, 0)),
     names="options['obstacle_centre']")
case("reset-centre-in-base", RESET, "{'obstacle_centre': (0, 0, 0)}",
     reset_with(obstacle_centre=(0, 0, 0)), names=("options['obstacle_centre']", "robot base"))
case("reset-offset-range", RESET, "{'obstacle_offset_range': (2, 0, 0)}",
     reset_with(obstacle_offset_range=(2, 0, 0)), names="options['obstacle_offset_range']")
case("reset-payload-range-order", RESET, "{'payload_range': (5, 1)}",
     reset_with(payload_range=(5, 1)), names=("options['payload_range']", "low <= high"))
case("reset-mismatch-range", RESET, "{'mismatch': 1.0}", reset_with(mismatch=1.0),
     names=("options['mismatch']", "[0.0, 0.5]"))
case("reset-mismatch-key", RESET, "{'mismatch': {'mas': 1}}", reset_with(mismatch={"mas": 1}),
     names=("options['mismatch']", "mass"))
case("reset-mismatch-factor", RESET, "{'mismatch': {'mass': 100}}",
     reset_with(mismatch={"mass": 100}), names=("options['mismatch']['mass']", "[0.1, 10.0]"))
case("reset-seed-str", RESET, "seed='x'", reset_with(seed="x"), GymError, names="Seed")
case("reset-seed-negative", RESET, "seed=-1", reset_with(seed=-1), GymError, names="Seed")


# ----------------------------------------------------------------------------- trajectory files
TRAJ = "trajectory files"


def traj_file(mutate: Callable[[dict], Any] | None = None, text: str | bytes | None = None,
              name: str = "traj.json") -> Callable[[Path], Any]:
    """Write a trajectory file (SHORT, mutated, or the raw ``text``) and build the env on it."""

    def run(tmp: Path) -> Any:
        p = inputs(tmp) / name
        if text is not None:
            if isinstance(text, bytes):
                p.write_bytes(text)
            else:
                p.write_text(text)
        else:
            doc = json.loads(json.dumps(SHORT.to_dict()))
            if mutate is not None:
                mutate(doc)
            p.write_text(json.dumps(doc))
        return make(trajectory=str(p))

    return run


def traj_missing(tmp: Path) -> Any:
    return make(trajectory=str(tmp / "in" / "nowhere.json"))


def traj_directory(tmp: Path) -> Any:
    return make(trajectory=str(inputs(tmp)))


def setp(path: str, value: Any) -> Callable[[dict], None]:
    """A mutation setting ``doc[a][b]...`` (path 'a.b.0') to ``value``."""

    def mutate(doc: dict) -> None:
        keys: list[Any] = [int(k) if k.isdigit() else k for k in path.split(".")]
        obj = doc
        for k in keys[:-1]:
            obj = obj[k]
        obj[keys[-1]] = value

    return mutate


def delete(key: str) -> Callable[[dict], None]:
    return lambda doc: doc.pop(key)


def positions_in_mm(doc: dict) -> None:
    doc["position"]["xyz"] = [[1000 * v for v in p] for p in doc["position"]["xyz"]]


def degrees_labelled(doc: dict) -> None:
    doc["units"]["angle"] = "deg"  # the values stay in rad: small angles in "deg"


def angles_rad_labelled_deg(tmp: Path) -> None:
    """Cannot be told apart in general: rad values declared as deg are read as (small)
    angles in deg; the env accepts them if that pose is reachable, else says why not."""
    try:
        env = traj_file(degrees_labelled)(tmp)
    except ValueError as exc:
        assert str(exc).startswith("trajectory is not reachable"), exc
        return
    alpha = env.unwrapped.trajectory.sample(0.0)[0][3]
    assert abs(alpha - math.radians(SHORT.sample(0.0)[0][3])) < 1e-12


case("traj-missing-file", TRAJ, "a path that does not exist", traj_missing,
     names=("trajectory", "nowhere.json", "No such file"))
case("traj-directory", TRAJ, "a folder", traj_directory, names=("trajectory", "directory"))
case("traj-not-json", TRAJ, "'{' (malformed JSON)", traj_file(text="{"),
     names=("trajectory", "not valid JSON"))
case("traj-empty", TRAJ, "an empty file", traj_file(text=""), names=("trajectory", "not valid JSON"))
case("traj-binary", TRAJ, "non-UTF-8 bytes", traj_file(text=b"\xff\xfe\x00garbage"),
     names=("trajectory", "traj.json"),
     fixed="puma_gym/task/trajectory.py:load_trajectory catches OSError only around read_text: a "
     "non-UTF-8 file raises a bare UnicodeDecodeError that does not name the file")
case("traj-json-list", TRAJ, "[] (not an object)", traj_file(text="[]"),
     names=("trajectory", "JSON object"))
case("traj-missing-field", TRAJ, "no 'alpha'", traj_file(delete("alpha")),
     names=("trajectory", "missing field 'alpha'"))
case("traj-unknown-field", TRAJ, "an extra field 'extra'", traj_file(setp("extra", 1)),
     names=("trajectory", "unknown field 'extra'", "allowed"))
case("traj-format", TRAJ, "format='other'", traj_file(setp("format", "other")),
     names=("trajectory", "format must be 'puma_gym.trajectory'"))
case("traj-version", TRAJ, "format_version=2", traj_file(setp("format_version", 2)),
     names=("trajectory", "format_version must be 1"))
case("traj-units-time", TRAJ, "units.time='ms'", traj_file(setp("units.time", "ms")),
     names=("trajectory", "units.time", "'s'"))
case("traj-units-position", TRAJ, "units.position='mm'", traj_file(setp("units.position", "mm")),
     names=("trajectory", "units.position", "'m'"))
case("traj-positions-in-mm", TRAJ, "positions in mm, units say m", traj_file(positions_in_mm),
     names=("trajectory is not reachable", "t = 0.0000 s", "from the shoulder"))
case("traj-angles-rad-as-deg", TRAJ, "angles in rad, units say deg: read as deg (accepted if "
     "reachable, else 'not reachable')",
     angles_rad_labelled_deg, expect=None)
case("traj-duration-negative", TRAJ, "duration=-1", traj_file(setp("duration", -1)),
     names=("trajectory", "duration must be > 0"))
case("traj-duration-str", TRAJ, "duration='8'", traj_file(setp("duration", "8")),
     names=("trajectory", "duration must be a number"))
case("traj-duration-huge", TRAJ, "duration=1e12 s", traj_file(
    lambda d: (setp("duration", 1e12)(d), setp("position.t.1", 1e12)(d))),
    names=("trajectory", "duration"),
    fixed="puma_gym/task/trajectory.py:check_reachable (called by Puma560AvoidEnv._check_trajectory) "
    "allocates np.linspace(0, duration, duration/dt + 1): duration=1e12 s raises MemoryError from "
    "numpy; Trajectory/trajectory_from_dict should bound duration (as MAX_KNOTS bounds knots)")
case("traj-knots-decreasing", TRAJ, "position.t=[0.1, 0.0]", traj_file(setp("position.t", [0.1, 0.0])),
     names=("trajectory", "position.t must be strictly increasing"))
case("traj-knot-after-end", TRAJ, "position.t=[0, 5] with duration 0.2",
     traj_file(setp("position.t", [0.0, 5.0])), names=("trajectory", "position.t", "duration"))
case("traj-knots-too-close", TRAJ, "position.t=[0, 1e-70] (found by fuzzing)",
     traj_file(setp("position.t", [0.0, 1e-70])), names=("trajectory", "position.t"),
     fixed="puma_gym/task/trajectory.py:_knot_times accepts any strictly increasing times: knots "
     "1e-70 s apart make _quintic_segment divide by h**5 == 0 (numpy 'divide by zero' "
     "warnings) and Trajectory.sample return NaN between them; the env accepts the file (its "
     "reachability check samples every 0.02 s). A minimum knot spacing would reject it")
case("traj-nan", TRAJ, "NaN in position.xyz", traj_file(setp("position.xyz.1.0", math.nan)),
     names=("trajectory", "position.xyz must be finite"))
case("traj-bool", TRAJ, "true in position.xyz", traj_file(setp("position.xyz.1.0", True)),
     names=("trajectory", "position.xyz", "booleans"))
case("traj-string-number", TRAJ, "'-0.0163' (a string) in position.xyz",
     traj_file(setp("position.xyz.1.0", str(SHORT.position_knots[1][1][0]))),
     names=("trajectory", "position.xyz"),
     fixed="puma_gym/task/trajectory.py:_number_array converts with np.asarray(dtype=float64), which "
     "parses strings: a quoted number in a knot list is silently accepted")
case("traj-string-time", TRAJ, "'0.2' (a string) in position.t",
     traj_file(setp("position.t.1", "0.2")), names=("trajectory", "position.t", "'0.2'"))
case("traj-duration-above-max", TRAJ, "duration=7200 s (MAX_DURATION = 3600 s)", traj_file(
    lambda d: (setp("duration", 7200.0)(d), setp("position.t.1", 7200.0)(d))),
    names=("trajectory", "duration", "MAX_DURATION"))
case("traj-too-many-knots", TRAJ, "1001 alpha knots (MAX_KNOTS = 1000)", traj_file(
    lambda d: d.update(alpha={"t": np.linspace(0, 0.2, 1001).tolist(), "value": [-1.08] * 1001})),
    names=("trajectory", "alpha", "MAX_KNOTS"))
case("traj-unreachable", TRAJ, "a waypoint 2 m away", traj_file(setp("position.xyz.1", [2.0, 0, 0])),
     names=("trajectory is not reachable", "unreachable"))
case("traj-at-base", TRAJ, "every waypoint at the shoulder",
     traj_file(setp("position.xyz", [[0, 0, 0], [0, 0, 0]])), names="trajectory is not reachable")
case("traj-too-fast", TRAJ, "a 0.6 m move in 0.05 s (branch jump)", traj_file(
    lambda d: (setp("position.t", [0.0, 0.05])(d), setp("position.xyz.1", [0.3, -0.3, 0.3])(d))),
    names=("trajectory is not reachable", "jumps"))
case("traj-ik-branch", TRAJ, "ik_branch='xyz'", traj_file(setp("ik_branch", "xyz")),
     names=("trajectory", "ik_branch"))


# ----------------------------------------------------------------------------- CLI
CLI = "CLI arguments"
SCEN = "scenario files"
QUICK = [
    "--quick", "--plant", "analytic", "--scenarios", "thesis", "--seeds", "0", "--jobs", "1",
    "--no-figures", "--no-progress", "--reps", "10", "--agent", "smc_mdi1/none",
]  # fmt: skip


class CLIError(Exception):
    """``python -m leaderboard`` refused its input: exit status and stderr."""


def run_cli(tmp: Path, argv: list[str], out: Path | None = None) -> None:
    """Run the leaderboard CLI in-process with ``argv`` (after :data:`QUICK`), results in
    ``tmp/out``; raise :class:`CLIError` with the exit status and stderr if it refuses.

    Bad input must be refused by ``prepare`` (its contract: "validate every input ...
    raises before anything is written"); an input ``prepare`` accepts fails the case at
    once instead of running the cells.
    """
    from leaderboard.__main__ import build_parser, main, prepare

    full = [*QUICK, *argv, "--out", str(out if out is not None else tmp / "out")]
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            args = build_parser().parse_args(full)
        except SystemExit as exc:
            raise CLIError(f"rc={exc.code}: {err.getvalue()}") from None
        args.argv = full
        try:
            prepare(args)
        except ValueError:
            pass  # refused up front: check what main() makes of it
        else:
            raise AssertionError(f"prepare() accepted {argv}: the run would go ahead")
        rc = main(full)
    if rc != 0:
        raise CLIError(f"rc={rc}: {err.getvalue()}")


def cli(*argv: str) -> Callable[[Path], None]:
    return lambda tmp: run_cli(tmp, list(argv))


def cli_out_is_file(tmp: Path) -> None:
    f = inputs(tmp) / "results.txt"
    f.write_text("not a folder")
    try:
        run_cli(tmp, [], out=f)
    finally:
        assert f.read_text() == "not a folder"


case("cli-jobs-zero", CLI, "--jobs 0", cli("--jobs", "0"), CLIError, names=("rc=2", "--jobs", ">= 1"))
case("cli-jobs-str", CLI, "--jobs x", cli("--jobs", "x"), CLIError, names=("rc=2", "--jobs", "int"))
case("cli-seeds-str", CLI, "--seeds x", cli("--seeds", "x"), CLIError, names=("rc=2", "--seeds", "0-4"))
case("cli-seeds-negative", CLI, "--seeds -1", cli("--seeds", "-1"), CLIError, names=("rc=2", "--seeds"))
case("cli-seeds-empty-range", CLI, "--seeds 5-2", cli("--seeds", "5-2"), CLIError,
     names=("rc=2", "--seeds selects no seed"))
case("cli-scenarios-unknown", CLI, "--scenarios nope", cli("--scenarios", "nope"), CLIError,
     names=("rc=2", "unknown scenario 'nope'", "known: all"))
case("cli-agent-unknown", CLI, "--agent smc_mdi9/none", cli("--agent", "smc_mdi9/none"), CLIError,
     names=("rc=2", "unknown agent 'smc_mdi9/none'", "did you mean"))
case("cli-agent-pattern", CLI, "--agent 'zzz/*'", cli("--agent", "zzz/*"), CLIError,
     names=("rc=2", "matches no agent"))
case("cli-agent-no-module", CLI, "--agent no_such_module:Policy",
     cli("--agent", "no_such_module_xyz:Policy"), CLIError, names=("rc=2", "cannot import module"))
case("cli-agent-no-attribute", CLI, "--agent tests.reliability._helpers:Nope",
     cli("--agent", "tests.reliability._helpers:Nope"), CLIError, names=("rc=2", "no attribute"))
case("cli-agent-no-action-mode", CLI, "--agent <object without action_mode>",
     cli("--agent", "tests.reliability._helpers:NoModePolicy"), CLIError,
     names=("rc=2", "action_mode", "'torque' or"))
case("cli-plant", CLI, "--plant bullet", cli("--plant", "bullet"), CLIError,
     names=("rc=2", "--plant", "mujoco"))
case("cli-traces", CLI, "--traces some", cli("--traces", "some"), CLIError, names=("rc=2", "--traces"))
case("cli-executor", CLI, "--executor dask", cli("--executor", "dask"), CLIError,
     names=("rc=2", "--executor", "ray"))
case("cli-unknown-flag", CLI, "--foo", cli("--foo"), CLIError, names=("rc=2", "--foo"))
case("cli-retry-without-resume", CLI, "--retry-failed", cli("--retry-failed"), CLIError,
     names=("rc=2", "--retry-failed needs --resume"))
case("cli-publish-quick", CLI, "--publish --quick", cli("--publish"), CLIError,
     names=("rc=2", "--publish"))
REPS_BUG = (
    "leaderboard/__main__.py:prepare does not validate --reps: the cells run and write "
    "leaderboard.csv, then aggregate() fails inside numpy (reps=-5: 'negative dimensions are "
    "not allowed'; reps=0: IndexError) with a traceback"
)
case("cli-reps-negative", CLI, "--reps -5", cli("--reps", "-5"), CLIError,
     names=("rc=2", "--reps"), fixed=REPS_BUG)
case("cli-reps-zero", CLI, "--reps 0", cli("--reps", "0"), CLIError, names=("rc=2", "--reps"),
     fixed=REPS_BUG)
case("cli-evaluator", CLI, "--evaluator no_such_module:run", cli("--evaluator", "nope_xyz:run"),
     CLIError, names=("rc=2", "--evaluator"),
     fixed="leaderboard/__main__.py:prepare does not resolve --evaluator: every cell fails with "
     "ModuleNotFoundError, the full report is written and the exit status is 0")
case("cli-out-is-file", CLI, "--out <an existing file>", cli_out_is_file, CLIError,
     names=("rc=2", "--out"),
     fixed="leaderboard/__main__.py:prepare does not check --out: runner.run_cells' mkdir raises a "
     "bare FileExistsError traceback out of main()")


# ----------------------------------------------------------------------------- scenario files
def scenario_file(mutate: Callable[[dict], Any] | None = None, text: str | None = None,
                  rehash: bool = True) -> Callable[[Path], None]:
    """Write a scenario file (the shipped one, its 'thesis' scenario mutated, re-hashed so
    only the mutation is wrong) and run the CLI on it."""

    def run(tmp: Path) -> None:
        from leaderboard.scenarios import SCENARIO_FILE, content_hash

        p = inputs(tmp) / "set.json"
        if text is not None:
            p.write_text(text)
        else:
            doc = json.loads(SCENARIO_FILE.read_text())
            if mutate is not None:
                mutate(doc)
            if rehash:
                doc["sha256"] = content_hash(doc)
            p.write_text(json.dumps(doc))
        run_cli(tmp, ["--scenario-file", str(p)])

    return run


def thesis_scenario(key: str, value: Any) -> Callable[[dict], None]:
    def mutate(doc: dict) -> None:
        doc["scenarios"][0][key] = value

    return mutate


def scenario_missing(tmp: Path) -> None:
    run_cli(tmp, ["--scenario-file", str(tmp / "in" / "nowhere.json")])


SCENARIO_ENV_BUG = (
    "leaderboard/cells.py:Scenario.__post_init__ and leaderboard/__main__.py:prepare do not "
    "check a scenario against the env (finite centre, obstacle placement, tool_length and "
    "obstacle_radius ranges, holdable payload): the file loads, every cell fails in the worker "
    "at gym.make, the report is written and the exit status is 0"
)
SCENARIO_FIELD_BUG = (
    "leaderboard/cells.py:Scenario.__post_init__ converts with a bare float(): a non-numeric "
    "obstacle_centre or payload gives \"could not convert string to float\" without naming the "
    "field"
)

case("scen-missing-file", SCEN, "a path that does not exist", scenario_missing, CLIError,
     names=("rc=2", "scenario file", "not found"))
case("scen-not-json", SCEN, "'{'", scenario_file(text="{"), CLIError,
     names=("rc=2", "not valid JSON"))
case("scen-wrong-format", SCEN, "format='other'", scenario_file(lambda d: d.update(format="x")),
     CLIError, names=("rc=2", "is not a puma-gym-scenarios/1 document"))
case("scen-edited", SCEN, "a value edited, hash not updated",
     scenario_file(thesis_scenario("mismatch", 0.1), rehash=False), CLIError,
     names=("rc=2", "does not match the hash it records"))
case("scen-unknown-key", SCEN, "scenario key 'colour'", scenario_file(thesis_scenario("colour", "red")),
     CLIError, names=("rc=2", "'thesis'", "unknown keys ['colour']"))
case("scen-task", SCEN, "task='x'", scenario_file(thesis_scenario("task", "x")), CLIError,
     names=("rc=2", "'thesis'", "task must be one of"))
case("scen-plant", SCEN, "plant='x'", scenario_file(thesis_scenario("plant", "x")), CLIError,
     names=("rc=2", "plant must be one of"))
case("scen-payload-range", SCEN, "payload=5000", scenario_file(thesis_scenario("payload", 5000)),
     CLIError, names=("rc=2", "payload must be in [0, 1000] N"))
case("scen-mismatch-range", SCEN, "mismatch=2", scenario_file(thesis_scenario("mismatch", 2)),
     CLIError, names=("rc=2", "mismatch must be in [0, 0.5]"))
case("scen-centre-shape", SCEN, "obstacle_centre=[1, 2]",
     scenario_file(thesis_scenario("obstacle_centre", [1, 2])), CLIError,
     names=("rc=2", "obstacle_centre must be 3 numbers"))
case("scen-duplicate", SCEN, "two scenarios named 'thesis'",
     scenario_file(lambda d: d["scenarios"].append(d["scenarios"][0])), CLIError,
     names=("rc=2", "duplicate scenario names"))
case("scen-centre-str", SCEN, "obstacle_centre='abc'",
     scenario_file(thesis_scenario("obstacle_centre", "abc")), CLIError,
     names=("rc=2", "obstacle_centre"), fixed=SCENARIO_FIELD_BUG)
case("scen-payload-str", SCEN, "payload='heavy'", scenario_file(thesis_scenario("payload", "heavy")),
     CLIError, names=("rc=2", "payload"), fixed=SCENARIO_FIELD_BUG)
case("scen-not-a-list", SCEN, "scenarios=5", scenario_file(lambda d: d.update(scenarios=5)),
     CLIError, names=("rc=2", "scenarios"),
     fixed="leaderboard/scenarios.py:load_scenarios iterates doc['scenarios'] unchecked: "
     "scenarios=5 gives \"'int' object is not iterable\" without naming the field")
case("scen-entry-not-object", SCEN, "scenarios=['thesis'] (found by fuzzing)",
     scenario_file(lambda d: d.update(scenarios=["thesis"])), CLIError, names=("rc=2", "scenarios"),
     fixed="leaderboard/cells.py:Scenario.from_dict calls data.get on each entry: a string or list "
     "entry (or scenarios given as a string or object) raises AttributeError, which "
     "leaderboard/scenarios.py:load_scenarios does not catch, so `python -m leaderboard` dies "
     "with a traceback")
case("scen-group", SCEN, "group='x'", scenario_file(thesis_scenario("group", "x")), CLIError,
     names=("rc=2", "group", "nominal"),
     fixed="leaderboard/cells.py:Scenario.__post_init__ does not check group against "
     "scenarios.GROUPS ('nominal', 'eval'): an unknown group is silently accepted")
case("scen-centre-mm", SCEN, "obstacle_centre in mm", scenario_file(
    thesis_scenario("obstacle_centre", [-250, -500, -400])), CLIError,
    names=("rc=2", "obstacle_centre"), fixed=SCENARIO_ENV_BUG)
case("scen-centre-in-base", SCEN, "obstacle_centre=[0, 0, 0]",
     scenario_file(thesis_scenario("obstacle_centre", [0, 0, 0])), CLIError,
     names=("rc=2", "obstacle_centre"), fixed=SCENARIO_ENV_BUG)
case("scen-centre-nan", SCEN, "obstacle_centre=[NaN, 0, 0]",
     scenario_file(thesis_scenario("obstacle_centre", [math.nan, 0, 0])), CLIError,
     names=("rc=2", "obstacle_centre"), fixed=SCENARIO_ENV_BUG)
case("scen-tool-negative", SCEN, "tool_length=-1", scenario_file(thesis_scenario("tool_length", -1)),
     CLIError, names=("rc=2", "tool_length"), fixed=SCENARIO_ENV_BUG)
case("scen-tool-mm", SCEN, "tool_length=56.25 (mm)",
     scenario_file(thesis_scenario("tool_length", 56.25)), CLIError, names=("rc=2", "tool_length"),
     fixed=SCENARIO_ENV_BUG)
case("scen-radius-zero", SCEN, "obstacle_radius=0",
     scenario_file(thesis_scenario("obstacle_radius", 0)), CLIError,
     names=("rc=2", "obstacle_radius"), fixed=SCENARIO_ENV_BUG)
case("scen-radius-mm", SCEN, "obstacle_radius=100 (mm)",
     scenario_file(thesis_scenario("obstacle_radius", 100)), CLIError,
     names=("rc=2", "obstacle_radius"), fixed=SCENARIO_ENV_BUG)
case("scen-payload-unholdable", SCEN, "payload=900 (beyond the static torque limits)",
     scenario_file(thesis_scenario("payload", 900)), CLIError, names=("rc=2", "payload"),
     fixed=SCENARIO_ENV_BUG)


# ----------------------------------------------------------------------------- gains
GAINS = "controller gains"
GAIN_BUG = (
    "baselines/base.py:gain_vector converts with np.asarray(value, dtype=float64), which parses "
    "strings and booleans (K='5' -> 5, K=True -> 1 are accepted) and otherwise raises numpy's "
    "own message, not naming the gain (K='a': \"could not convert string to float: 'a'\"; "
    "K={'a': 1}: a TypeError that baselines/__init__.py:make_controller re-raises as an unknown "
    "keyword, \"float() argument must be ...\")"
)


CONTROL_DT_BUG = (
    "baselines/__init__.py:BaselinePolicy.__init__ stores float(control_dt) unchecked: "
    "control_dt=0 is accepted and predict() fails later ('dt a positive period'); "
    "control_dt='x' raises a bare float() error that does not name control_dt"
)


def gains(name: str, avoidance: str = "none", **params: Any) -> Callable[[Path], Any]:
    import baselines

    return lambda _tmp: baselines.make(name, avoidance, trajectory=SHORT, **params)


def predict_nan_observation(_tmp: Path) -> Any:
    import baselines

    policy = baselines.make("smc_mdi1", trajectory=SHORT)
    obs, _ = make().reset(seed=0)
    policy.reset()
    return policy.predict(np.full(obs.shape, np.nan))


case("gain-controller-name", GAINS, "make('smc_mdi')", gains("smc_mdi"),
     names=("controller 'smc_mdi'", "did you mean", "allowed"))
case("gain-avoidance-name", GAINS, "make(..., 'x')", gains("smc_mdi1", "x"),
     names=("avoidance method 'x'", "allowed"))
case("gain-unknown", GAINS, "zzz=1", gains("smc_mdi1", zzz=1), names=("zzz", "allowed parameters"))
case("gain-negative", GAINS, "K=-1", gains("smc_mdi1", K=-1), names=("K", ">= 0"))
case("gain-nan", GAINS, "K=nan", gains("smc_mdi1", K=math.nan), names=("K", "finite"))
case("gain-inf", GAINS, "K=inf", gains("smc_mdi1", K=math.inf), names=("K", "finite"))
case("gain-length", GAINS, "K=[1, 2]", gains("smc_mdi1", K=[1, 2]), names=("K", "6 entries"))
case("gain-zero-lam", GAINS, "lam=0", gains("smc_mdi1", lam=0), names=("lam", "> 0"))
case("gain-negative-phi", GAINS, "phi=-1", gains("smc_mdi1", phi=-1), names=("phi", "> 0"))
case("gain-switching", GAINS, "switching='sgn'", gains("smc_mdi1", switching="sgn"),
     names=("switching", "sign"))
case("gain-ct-kp", GAINS, "computed_torque Kp=-1", gains("computed_torque", Kp=-1), names=("Kp", "> 0"))
case("gain-ct-kp-length", GAINS, "computed_torque Kp=[1, 2, 3]", gains("computed_torque", Kp=[1, 2, 3]),
     names=("Kp", "5 entries"))
case("gain-smc2-leakage", GAINS, "smc_mdi2 leakage=-1", gains("smc_mdi2", leakage=-1),
     names=("leakage", ">= 0"))
case("gain-casif-unknown", GAINS, "casif1 zzz=1", gains("casif1", zzz=1), names=("zzz", "allowed"))
case("gain-casif2-repair", GAINS, "casif2 repair='x'", gains("casif2", repair="x"),
     names=("repair", "ks"))
case("gain-avoidance-param", GAINS, "repulsive_forces avoidance_params={'zz': 1}",
     gains("smc_mdi1", "repulsive_forces", avoidance_params={"zz": 1}), names=("zz", "allowed"))
case("gain-avoidance-d0", GAINS, "repulsive_forces avoidance_params={'d0': -1}",
     gains("smc_mdi1", "repulsive_forces", avoidance_params={"d0": -1}), names=("d0", "> 0"))
case("gain-tool-length", GAINS, "tool_length=-1", gains("smc_mdi1", tool_length=-1),
     names="tool_length")
case("gain-task", GAINS, "task='x'", gains("smc_mdi1", task="x"), names=("task", "thesis"))
case("gain-trajectory-missing", GAINS, "trajectory='/nowhere.json'",
     lambda _t: __import__("baselines").make("smc_mdi1", trajectory="/nowhere/traj.json"),
     names=("trajectory", "/nowhere/traj.json"))
case("gain-str", GAINS, "K='a'", gains("smc_mdi1", K="a"), names="K",
     fixed=GAIN_BUG)
case("gain-str-number", GAINS, "K='5'", gains("smc_mdi1", K="5"), names="K",
     fixed=GAIN_BUG)
case("gain-bool", GAINS, "K=True", gains("smc_mdi1", K=True), names="K",
     fixed=GAIN_BUG)
case("gain-dict", GAINS, "K={'a': 1}", gains("smc_mdi1", K={"a": 1}), names="K must",
     fixed=GAIN_BUG)
case("gain-bool-list", GAINS, "K=[True] * 6", gains("smc_mdi1", K=[True] * 6), names="K must")
case("gain-payload-str", GAINS, "payload='300'", gains("smc_mdi1", payload="300"),
     names=("payload", "[0, 1000]"))
case("gain-control-dt-zero", GAINS, "control_dt=0", gains("smc_mdi1", control_dt=0),
     names=("control_dt", "(0, 0.1]"),
     fixed=CONTROL_DT_BUG)
case("gain-control-dt-str", GAINS, "control_dt='x'", gains("smc_mdi1", control_dt="x"),
     names="control_dt",
     fixed=CONTROL_DT_BUG)
case("gain-reference-mode", GAINS, "reference_mode='x'", gains("smc_mdi1", reference_mode="x"),
     names=("reference_mode", "clik"),
     fixed="baselines/reference.py:JointReferenceGenerator.__init__ names the argument 'mode' "
     "(\"mode must be one of\"), the user passed reference_mode to baselines.make")
case("gain-ik-branch", GAINS, "ik_branch='zzz'", gains("smc_mdi1", ik_branch="zzz"),
     names=("ik_branch", "(l|r)(u|d)(n|f)"),
     fixed="baselines/reference.py:JointReferenceGenerator (puma_gym/robot/ik.py:IKBranch.coerce) "
     "says 'branch code must be ...' without naming ik_branch (the env prefixes 'ik_branch: ')")
case("gain-payload-negative", GAINS, "payload=-5", gains("smc_mdi1", payload=-5),
     names=("payload", "[0, 1000]"),
     fixed="baselines/__init__.py:make_controller passes payload to the controller's "
     "ClosedFormModel(nominal_payload=...) unchecked: a negative payload is accepted")
case("gain-predict-nan-obs", GAINS, "BaselinePolicy.predict(NaN observation)",
     predict_nan_observation, names=("observation", "finite"),
     fixed="baselines/__init__.py:BaselinePolicy.predict does not check the observation: a NaN "
     "observation fails inside the reference generator as 'q0 must be finite'")


# ----------------------------------------------------------------------------- model files
MODEL = "model files"
N_OBS = 36  # thesis task


@functools.cache
def checkpoint() -> Path:
    """A real (tiny, untrained) SAC checkpoint: model.zip + config.json, made once."""
    pytest.importorskip("stable_baselines3")
    import gymnasium as gym
    import stable_baselines3 as sb3
    from gymnasium import spaces

    class Env(gym.Env):
        observation_space = spaces.Box(-np.inf, np.inf, (N_OBS,), np.float64)
        action_space = spaces.Box(-1.0, 1.0, (6,), np.float32)

        def reset(self, seed=None, options=None):  # noqa: ANN001, ANN202
            return np.zeros(N_OBS), {}

        def step(self, action):  # noqa: ANN001, ANN202
            return np.zeros(N_OBS), 0.0, False, False, {}

    folder = Path(tempfile.mkdtemp(prefix="puma_rel_ckpt_")) / "ckpt"
    folder.mkdir()
    import atexit

    atexit.register(shutil.rmtree, folder.parent, True)
    model = sb3.SAC("MlpPolicy", Env(), policy_kwargs={"net_arch": [8]}, buffer_size=10,
                    learning_starts=0, device="cpu")
    model.save(folder / "model.zip")
    (folder / "config.json").write_text(json.dumps({
        "algo": "SAC", "env_id": SM, "env_kwargs": {"task": "thesis"},
        "policy_kwargs": {"net_arch": [8]},
    }))
    return folder


def members() -> dict[str, bytes]:
    with zipfile.ZipFile(checkpoint() / "model.zip") as zf:
        return {n: zf.read(n) for n in zf.namelist()}


class _OpensAFile:
    """Unpickling this creates the file ``path`` (proof that a loader ran pickled code)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (str(self.path), "w"))


def write_ckpt(tmp: Path, name: str, config: Any = None, zip_bytes: bytes | None = None,
               zip_members: dict[str, bytes] | None = None) -> Path:
    """A checkpoint folder derived from :func:`checkpoint` (config, zip bytes or members)."""
    folder = inputs(tmp) / name
    folder.mkdir()
    cfg = config if config is not None else json.loads((checkpoint() / "config.json").read_text())
    (folder / "config.json").write_text(cfg if isinstance(cfg, str) else json.dumps(cfg))
    if zip_bytes is not None:
        (folder / "model.zip").write_bytes(zip_bytes)
    else:
        with zipfile.ZipFile(folder / "model.zip", "w") as zf:
            for k, v in (zip_members if zip_members is not None else members()).items():
                zf.writestr(k, v)
    return folder


def evil_members(marker: Path) -> dict[str, bytes]:
    m = members()
    data = json.loads(m["data"])
    data["reliability_probe"] = {":serialized:": base64.b64encode(pickle.dumps(_OpensAFile(marker))).decode()}
    return {**m, "data": json.dumps(data).encode()}


def safe_load(build: Callable[[Path], Path], **kw: Any) -> Callable[[Path], Any]:
    def run(tmp: Path) -> Any:
        from agents.loading import load_agent

        return load_agent(build(tmp), **kw)

    return run


def lb_agent(build: Callable[[Path], Path]) -> Callable[[Path], Any]:
    def run(tmp: Path) -> Any:
        from leaderboard import registry

        return registry.validate_agent(registry.resolve_agents([str(build(tmp))])[0])

    return run


def truncated(tmp: Path) -> Path:
    raw = (checkpoint() / "model.zip").read_bytes()
    return write_ckpt(tmp, "truncated", zip_bytes=raw[: len(raw) // 2])


def no_code_runs_safe_loader(tmp: Path) -> None:
    """agents.loading.load_agent ignores pickled entries of ``data`` and refuses a pickled
    ``policy.pth``: neither runs."""
    from agents.loading import CheckpointError, load_agent

    marker = inputs(tmp) / "PWNED"
    agent = load_agent(write_ckpt(tmp, "evil_data", zip_members=evil_members(marker)))
    assert agent.observation_shape == (N_OBS,)
    pth = {**members(), "policy.pth": pickle.dumps(_OpensAFile(marker))}
    with warnings.catch_warnings():  # torch notes the pickle protocol it refuses to run
        warnings.simplefilter("ignore", UserWarning)
        with pytest.raises(CheckpointError, match="policy.pth is not a plain tensor state dict"):
            load_agent(write_ckpt(tmp, "evil_pth", zip_members=pth))
    assert not marker.exists(), "the safe loader ran pickled code"


def no_code_runs_leaderboard(tmp: Path) -> None:
    from leaderboard import registry

    marker = inputs(tmp) / "PWNED"
    folder = write_ckpt(tmp, "evil_data", zip_members=evil_members(marker))
    with contextlib.suppress(registry.AgentError):
        registry.validate_agent(registry.resolve_agents([str(folder / "model.zip")])[0])
    assert not marker.exists(), "validating a user model file ran code pickled in it"


def agent_predict(obs: Any) -> Callable[[Path], Any]:
    def run(_tmp: Path) -> Any:
        from agents.loading import load_agent

        return load_agent(checkpoint()).predict(obs)

    return run


def fake_sb3_zip(tmp: Path, name: str, obs: int, act: int = 6) -> Path:
    data = {
        "policy_class": {"__module__": "stable_baselines3.sac.policies"},
        "observation_space": {"_shape": f"[{obs}]"},
        "action_space": {"_shape": f"[{act}]"},
    }
    p = inputs(tmp) / name
    with zipfile.ZipFile(p, "w") as zf:
        zf.writestr("data", json.dumps(data))
    return p


try:
    from agents.loading import CheckpointError
except ImportError:  # pragma: no cover - agents/ is being built
    CheckpointError = ValueError  # type: ignore[misc,assignment]
try:
    from leaderboard.registry import AgentError
except ImportError:  # pragma: no cover
    AgentError = ValueError  # type: ignore[misc,assignment]

case("model-lb-missing", MODEL, "--agent nowhere/model.zip",
     lb_agent(lambda t: t / "in" / "nowhere" / "model.zip"), AgentError, names=("model.zip", "not found"))
case("model-lb-not-zip", MODEL, "--agent <text file>.zip",
     lb_agent(lambda t: (inputs(t) / "x.zip", (inputs(t) / "x.zip").write_text("hello"))[0]),
     AgentError, names=("x.zip", "not a readable Stable-Baselines3 model"))
case("model-lb-truncated", MODEL, "--agent <half a real model.zip>",
     lb_agent(lambda t: truncated(t) / "model.zip"), AgentError, names="model.zip")
case("model-lb-obs-shape", MODEL, "--agent <model for 17-dim observations>",
     lb_agent(lambda t: fake_sb3_zip(t, "o17.zip", 17)), AgentError,
     names=("o17.zip", "observation shape (17,)", "sizes by task"))
case("model-lb-action-shape", MODEL, "--agent <model with 3 actions>",
     lb_agent(lambda t: fake_sb3_zip(t, "a3.zip", N_OBS, 3)), AgentError,
     names=("a3.zip", "action shape (3,)", "(6,)"))
case("model-lb-pickled-code", MODEL, "--agent <model.zip whose data holds pickled code>",
     no_code_runs_leaderboard, expect=None,
     fixed="leaderboard/registry.py:validate_agent (full_load) and load_policy load user model files "
     "with SB3's cls.load, which cloudpickle-loads every ':serialized:' entry of the zip's data: "
     "`python -m leaderboard --agent x.zip` runs code embedded in x.zip (agents/loading.py:"
     "load_agent is the safe loader)")
case("model-missing", MODEL, "load_agent(<no such folder>)",
     safe_load(lambda t: t / "in" / "nowhere"), CheckpointError, names=("nowhere", "not found"))
case("model-no-config", MODEL, "model.zip without config.json", safe_load(
    lambda t: (lambda f: (f / "config.json").unlink() or f)(write_ckpt(t, "nocfg"))),
    CheckpointError, names=("config.json", "not found"))
case("model-config-not-json", MODEL, "config.json = '{'",
     safe_load(lambda t: write_ckpt(t, "cfgjson", config="{")), CheckpointError,
     names=("config.json", "not valid JSON"))
case("model-config-list", MODEL, "config.json = []",
     safe_load(lambda t: write_ckpt(t, "cfglist", config="[]")), CheckpointError,
     names=("config.json", "JSON object"))
case("model-gate-order", MODEL, "action_gate={'open_m': 0.01, 'full_m': 0.05}",
     safe_load(lambda t: write_ckpt(t, "gateorder", config={
         **json.loads((checkpoint() / "config.json").read_text()),
         "action_gate": {"open_m": 0.01, "full_m": 0.05}})),
     CheckpointError, names=("config.json", "action_gate", "open_m must be above full_m"))
case("model-gate-key", MODEL, "action_gate={'width': 3}",
     safe_load(lambda t: write_ckpt(t, "gatekey", config={
         **json.loads((checkpoint() / "config.json").read_text()), "action_gate": {"width": 3}})),
     CheckpointError, names=("config.json", "action_gate", "unknown keys ['width']"))
case("model-gate-kind", MODEL, "action_gate={'kind': 'oracle'}",
     safe_load(lambda t: write_ckpt(t, "gatekind", config={
         **json.loads((checkpoint() / "config.json").read_text()), "action_gate": {"kind": "oracle"}})),
     CheckpointError, names=("config.json", "action_gate", "gate kind must be one of", "foresight"))
case("model-gate-task", MODEL, "action_gate task 'position' on a thesis-task interface",
     safe_load(lambda t: write_ckpt(t, "gatetask", config={
         **json.loads((checkpoint() / "config.json").read_text()),
         "action_gate": {"task": "position"}})),
     CheckpointError, names=("config.json", "action_gate task 'position'", "env_kwargs.task 'thesis'"))
case("model-algo", MODEL, "algo='XYZ'", safe_load(lambda t: write_ckpt(t, "algo", config={"algo": "XYZ"})),
     CheckpointError, names=("algo 'XYZ'", "PPO", "SAC"))
case("model-not-zip", MODEL, "model.zip = 'hello'",
     safe_load(lambda t: write_ckpt(t, "notzip", zip_bytes=b"hello")), CheckpointError,
     names=("model.zip", "not a zip file"))
case("model-truncated", MODEL, "half a real model.zip", safe_load(truncated), CheckpointError,
     names="model.zip")
case("model-no-data", MODEL, "zip without 'data'", safe_load(lambda t: write_ckpt(
    t, "nodata", zip_members={k: v for k, v in members().items() if k != "data"})),
    CheckpointError, names=("model.zip", "no 'data' member"))
case("model-no-weights", MODEL, "zip without 'policy.pth'", safe_load(lambda t: write_ckpt(
    t, "nopth", zip_members={k: v for k, v in members().items() if k != "policy.pth"})),
    CheckpointError, names=("model.zip", "no 'policy.pth' member"))
case("model-data-not-json", MODEL, "'data' = binary", safe_load(lambda t: write_ckpt(
    t, "datajson", zip_members={**members(), "data": b"\x80garbage"})),
    CheckpointError, names=("model.zip", "data is not JSON"))
case("model-wrong-net", MODEL, "net_arch [16] in config, weights for [8]", safe_load(lambda t: write_ckpt(
    t, "net", config={"algo": "SAC", "policy_kwargs": {"net_arch": [16]}})),
    CheckpointError, names=("weights do not fit", "net_arch"))
case("model-activation", MODEL, "activation_fn='os.system'", safe_load(lambda t: write_ckpt(
    t, "act", config={"algo": "SAC", "policy_kwargs": {"net_arch": [8], "activation_fn": "os.system"}})),
    CheckpointError, names=("activation_fn 'os.system'", "ReLU"))
case("model-config-shape", MODEL, "config observation_shape [30], model 36", safe_load(lambda t: write_ckpt(
    t, "cshape", config={"algo": "SAC", "observation_shape": [30], "policy_kwargs": {"net_arch": [8]}})),
    CheckpointError, names=("observation_shape (30,)", "(36,)"))
case("model-wrong-task", MODEL, "thesis model loaded for task='position'",
     safe_load(lambda t: checkpoint(), task="position"), CheckpointError,
     names=("observation shape (36,)", "'position'", "(30,)"))
case("model-pickled-code", MODEL, "pickled code in 'data' or as 'policy.pth'",
     no_code_runs_safe_loader, expect=None)
case("model-predict-shape", MODEL, "agent.predict(zeros(5))", agent_predict(np.zeros(5)),
     names=("shape (36,)", "(5,)"))
case("model-predict-nan", MODEL, "agent.predict(NaN observation)", agent_predict(np.full(N_OBS, np.nan)),
     names=("observation", "finite"),
     fixed="agents/loading.py:ResidualAgent.predict passes a NaN observation to torch, which fails "
     "deep inside torch.distributions ('Expected parameter loc ... to satisfy the constraint Real()')")


# ----------------------------------------------------------------------------- control stack
STACK = "control stack"


def stack_step(fast: bool = True, reference_mode: str = "clik", **extra: Any) -> Callable[[Path], Any]:
    """One ControlStack.step at t = 0 with the given extra self-motion arguments."""

    def run(_tmp: Path) -> Any:
        import baselines

        stack = baselines.make_stack("smc_mdi1", reference_mode=reference_mode, trajectory=SHORT)
        stack.fast = fast
        q0 = stack.reference.reset().q_d
        stack.reset(q0)
        return stack.torque(0.0, q0, np.zeros(6), 1e-3, **extra)

    return run


def reference_step_thesis_with_rate(_tmp: Path) -> Any:
    from puma_gym.control.reference import JointReferenceGenerator

    gen = JointReferenceGenerator(SHORT)
    gen.reset()
    return gen.step(0.0, 1e-3, qs_ddot=np.zeros(6))


STACK_EXTRA_BUG = (
    "baselines/stack.py:ControlStack.step/torque did not check extra_self_motion: a NaN went "
    "through the compiled path into NaN torques, and a wrong shape raised numpy's broadcast "
    "error without naming the argument"
)
case("stack-extra-nan", STACK, "torque(..., extra_self_motion=[nan] * 6)",
     stack_step(extra_self_motion=np.full(6, np.nan)), names=("extra_self_motion", "finite"),
     fixed=STACK_EXTRA_BUG)
case("stack-extra-shape", STACK, "torque(..., extra_self_motion=zeros(5)), numpy path",
     stack_step(fast=False, extra_self_motion=np.zeros(5)), names=("extra_self_motion", "(6,)"),
     fixed=STACK_EXTRA_BUG)
case("stack-rate-nan", STACK, "torque(..., extra_self_motion_rate=[nan] * 6)",
     stack_step(extra_self_motion_rate=np.full(6, np.nan)),
     names=("extra_self_motion_rate", "finite"))
case("stack-rate-shape", STACK, "torque(..., extra_self_motion_rate=zeros(5))",
     stack_step(extra_self_motion_rate=np.zeros(5)), names=("extra_self_motion_rate", "(6,)"))
case("stack-rate-thesis-mode", STACK, "extra_self_motion_rate with reference_mode='thesis'",
     stack_step(reference_mode="thesis", extra_self_motion_rate=np.zeros(6)),
     names=("extra_self_motion_rate", "clik"))
case("reference-rate-thesis-mode", STACK, "JointReferenceGenerator(mode='thesis').step(qs_ddot=...)",
     reference_step_thesis_with_rate, names=("qs_ddot", "clik"))


def stack_late_reference(**kw: Any) -> Callable[[Path], Any]:
    """make_stack under the H6 reading (reference_timing='one_period_late') with ``kw``
    (``reading=`` in ``kw`` replaces it)."""

    def run(_tmp: Path) -> Any:
        import baselines
        from puma_gym.readings import Reading

        args: dict[str, Any] = {"reading": Reading(reference_timing="one_period_late"), **kw}
        return baselines.make_stack("smc_mdi1", trajectory=SHORT, **args)

    return run


def delayed_trajectory(delay: Any) -> Callable[[Path], Any]:
    def run(_tmp: Path) -> Any:
        from puma_gym.task.trajectory import DelayedTrajectory

        return DelayedTrajectory(SHORT, delay)

    return run


case("stack-late-reference-no-period", STACK, "reading.reference_timing='one_period_late', no control_dt",
     stack_late_reference(), names=("control_dt", "one_period_late"))
case("stack-late-reference-bad-period", STACK, "reading.reference_timing='one_period_late', control_dt=0",
     stack_late_reference(control_dt=0.0), names="control_dt")
case("stack-control-dt-negative", STACK, "make_stack(..., control_dt=-1.0), consistent reading",
     stack_late_reference(reading=None, control_dt=-1.0), names="control_dt")
case("trajectory-delay-negative", STACK, "DelayedTrajectory(trajectory, -1e-3)",
     delayed_trajectory(-1e-3), names=("delay", "(0, 0.1]"))
case("trajectory-delay-str", STACK, "DelayedTrajectory(trajectory, '1ms')",
     delayed_trajectory("1ms"), names="delay")

# ----------------------------------------------------------------------------- files read from users
FILES = "files read from users"
ZIP_BOMB_LB = (
    "leaderboard/registry.py:_zip_metadata reads the whole 'data' member (zf.read) before any "
    "size check: a 1 MB model.zip whose data inflates to 1 GB took 2.1 GB of memory before the "
    "refusal (the 64 MB guard of agents/loading.py was skipped on the leaderboard path)"
)
CONFIG_READ_BUG = (
    "agents/loading.py:read_config and leaderboard/registry.py:_read_config read config.json "
    "whole (read_text after exists()/is_file()): a config.json symlinked to /dev/zero grew "
    "past 3 GB in 4 s, a FIFO hung the reader, a 4 GB sparse file was read whole"
)
TRAJ_READ_BUG = (
    "puma_gym/task/trajectory.py:load_trajectory reads the file whole (read_text) and lets "
    "json.loads' RecursionError out: env_kwargs.trajectory '/dev/zero' in a checkpoint's "
    "config.json (leaderboard and agents.evaluate) grew past 3 GB, a FIFO hung"
)
SCEN_READ_BUG = (
    "leaderboard/scenarios.py:load_scenarios reads the scenario file whole (read_text): "
    "--scenario-file /dev/zero grew without bound, and a document nested 200,000 deep raised "
    "RecursionError out of main()"
)
NET_ARCH_BUG = (
    "agents/loading.py:load_agent builds the network from policy_kwargs before any bound: "
    "net_arch [40000, 40000] in a 1 KB config.json allocated > 3 GB before the weights were "
    "checked"
)
SPACE_SIZE_BUG = (
    "agents/loading.py:load_agent builds spaces.Box from the zip's observation_space._shape "
    "unbounded: [1000000000] allocated > 3 GB (low/high arrays) in load_agent without task= "
    "and in agents.evaluate"
)
ENV_ID_BUG = (
    "config.json env_id was not checked against puma_gym.ENV_IDS: 'this:Foo-v0' reached "
    "gym.make, which imports the module 'this' (the Zen of Python is printed) before failing"
)
ZIP_TRACEBACK_BUG = (
    "agents/loading.py:_read_member and leaderboard/registry.py:_zip_metadata let zipfile's "
    "own errors out as tracebacks: a bad CRC (BadZipFile), corrupt deflate data (zlib.error), "
    "an encrypted member (RuntimeError), compression method 99 (NotImplementedError); a JSON "
    "config nested 200,000 deep raised RecursionError"
)
CONFIG_TYPE_BUG = (
    "agents/loading.py:load_agent and leaderboard/registry.py:_spec_from_config/_space_shape "
    "do not check the types of config fields: \"observation_shape\": 30 and \"env_kwargs\": "
    "[1, 2] raise TypeError, _shape \"abc\" and a non-UTF-8 config.json (registry) give "
    "messages that do not name the file"
)
EVALUATE_BUG = (
    "agents/evaluate.py:main catches only CheckpointError: an env kwarg of the checkpoint "
    "the env refuses (gymnasium's or the env's ValueError) ends in a traceback, exit 1"
)
STOCHASTIC_BUG = (
    "leaderboard/registry.py:_spec_from_config and agents/loading.py:load_agent read "
    "\"stochastic\": \"false\" as True (bool('false'))"
)

_ZERO_MB = b"\0" * (1 << 20)


@functools.cache
def deflated_zeros(mib: int) -> tuple[bytes, int]:
    """A raw deflate stream of ``mib`` MiB of zeros, built from one compressed MiB (after a
    full flush, each MiB compresses to the same bytes: 1 KB each), and its CRC-32."""
    import zlib

    c = zlib.compressobj(9, zlib.DEFLATED, -15)
    block = c.compress(_ZERO_MB) + c.flush(zlib.Z_FULL_FLUSH)
    stream = block * mib + c.flush(zlib.Z_FINISH)
    crc = 0
    for _ in range(mib):
        crc = zlib.crc32(_ZERO_MB, crc)
    return stream, crc


def raw_zip(entries: list[dict[str, Any]]) -> bytes:
    """A zip archive written byte by byte, so its headers can lie: each entry has ``name``
    and ``payload`` (the stored bytes) and optionally ``method`` (0), ``crc`` (of the
    payload), ``size`` (the uncompressed size its headers declare) and ``flags``."""
    import struct
    import zlib

    out, central = bytearray(), bytearray()
    for e in entries:
        name, payload = e["name"].encode(), e["payload"]
        method, flags = e.get("method", 0), e.get("flags", 0)
        crc = e.get("crc", zlib.crc32(payload))
        size = e.get("size", len(payload))
        offset = len(out)
        out += struct.pack("<4s5H3L2H", b"PK\x03\x04", 20, flags, method, 0, 0x21, crc,
                           len(payload), size, len(name), 0) + name + payload
        central += struct.pack("<4s6H3L5H2L", b"PK\x01\x02", 20, 20, flags, method, 0, 0x21,
                               crc, len(payload), size, len(name), 0, 0, 0, 0, 0, offset) + name
    n = len(entries)
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, n, n, len(central), len(out), 0)
    return bytes(out + central + end)


def with_data(**entry: Any) -> Callable[[Path], Path]:
    """A checkpoint folder whose model.zip has a hand-made 'data' member (``entry``: the
    :func:`raw_zip` fields; default the real data, stored) and the real weights."""

    def build(tmp: Path) -> Path:
        m = members()
        data = {"name": "data", "payload": m["data"], **entry}
        zbytes = raw_zip([data, {"name": "policy.pth", "payload": m["policy.pth"]}])
        return write_ckpt(tmp, f"zip_{abs(hash(repr(sorted(entry))))}", zip_bytes=zbytes)

    return build


def zip_bomb(lying: bool = False) -> Callable[[Path], Path]:
    """model.zip (1 MB) whose 'data' inflates to 1 GiB of zeros; ``lying``: its headers
    say 1000 bytes."""

    def build(tmp: Path) -> Path:
        stream, crc = deflated_zeros(1024)
        size = 1000 if lying else 1024 << 20
        return with_data(payload=stream, method=8, crc=crc, size=size)(tmp)

    return build


def many_members(tmp: Path) -> Path:
    entries = [{"name": f"m{i}", "payload": b""} for i in range(300)]
    m = members()
    entries += [{"name": "data", "payload": m["data"]}, {"name": "policy.pth", "payload": m["policy.pth"]}]
    return write_ckpt(tmp, "many", zip_bytes=raw_zip(entries))


def ckpt_config(name: str, **changes: Any) -> Callable[[Path], Path]:
    """The checkpoint with its config.json updated by ``changes``."""

    def build(tmp: Path) -> Path:
        cfg = json.loads((checkpoint() / "config.json").read_text())
        cfg.update(changes)
        return write_ckpt(tmp, name, config=cfg)

    return build


def ckpt_config_file(name: str, make_file: Callable[[Path], None]) -> Callable[[Path], Path]:
    """The checkpoint whose config.json is made by ``make_file(path)`` (a link, FIFO, ...)."""

    def build(tmp: Path) -> Path:
        folder = write_ckpt(tmp, name)
        (folder / "config.json").unlink()
        make_file(folder / "config.json")
        return folder

    return build


def ckpt_data(name: str, space: str, shape: Any) -> Callable[[Path], Path]:
    """The checkpoint whose zip's data has ``space``'s _shape set to ``shape``."""

    def build(tmp: Path) -> Path:
        m = members()
        data = json.loads(m["data"])
        data[space]["_shape"] = shape
        return write_ckpt(tmp, name, zip_members={**m, "data": json.dumps(data).encode()})

    return build


def lb_folder(build: Callable[[Path], Path]) -> Callable[[Path], Any]:
    """``--agent <folder>/model.zip`` through the registry (resolve + validate, full load)."""
    return lb_agent(lambda t: build(t) / "model.zip")


def link_to(target: str) -> Callable[[Path], None]:
    return lambda p: p.symlink_to(target)


def sparse_file(p: Path) -> None:
    with open(p, "wb") as f:
        f.truncate(4 << 30)  # 4 GiB, no block on disk


def deep_json(p: Path) -> None:
    p.write_text("[" * 200_000 + "]" * 200_000)


def fifo(p: Path) -> None:
    import os
    import threading
    import time

    os.mkfifo(p)

    def unblock() -> None:  # if a reader blocks on the FIFO, give it EOF after 10 s
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            time.sleep(0.5)
        with contextlib.suppress(OSError):
            os.close(os.open(p, os.O_WRONLY | os.O_NONBLOCK))

    threading.Thread(target=unblock, daemon=True).start()


def not_imported(module: str, run: Callable[[Path], Any]) -> Callable[[Path], Any]:
    """``run``, then check that ``module`` was not imported by it."""
    import sys

    def wrapped(tmp: Path) -> Any:
        assert module not in sys.modules
        try:
            return run(tmp)
        finally:
            assert module not in sys.modules, f"{module} was imported"

    return wrapped


def traj_special(make_file: Callable[[Path], None]) -> Callable[[Path], Any]:
    def run(tmp: Path) -> Any:
        p = inputs(tmp) / "special.json"
        make_file(p)
        return make(trajectory=str(p))

    return run


def scen_special(make_file: Callable[[Path], None]) -> Callable[[Path], None]:
    def run(tmp: Path) -> None:
        p = inputs(tmp) / "special.json"
        make_file(p)
        run_cli(tmp, ["--scenario-file", str(p)])

    return run


def run_evaluate(tmp: Path, argv: list[str]) -> None:
    """``python -m agents.evaluate`` in-process; :class:`CLIError` with the exit status and
    stderr if it refuses."""
    from agents.evaluate import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main([*argv, "--no-progress", "--plant", "analytic"])
    if rc != 0:
        raise CLIError(f"rc={rc}: {err.getvalue()}")


def evaluate_on(build: Callable[[Path], Path]) -> Callable[[Path], None]:
    return lambda tmp: run_evaluate(tmp, [str(build(tmp))])


DEV_ZERO = "/dev/zero"
case("file-lb-zip-bomb", FILES, "--agent <1 MB model.zip whose data inflates to 1 GiB>",
     lb_folder(zip_bomb()), AgentError, names=("model.zip", "'data'", "4194304 byte limit"),
     fixed=ZIP_BOMB_LB)
case("file-zip-bomb", FILES, "load_agent(<1 MB model.zip whose data inflates to 1 GiB>)",
     safe_load(zip_bomb()), CheckpointError, names=("model.zip", "'data'", "byte limit"))
case("file-zip-bomb-lying", FILES, "--agent <the zip bomb, its headers say 1000 bytes>",
     lb_folder(zip_bomb(lying=True)), AgentError, names=("model.zip", "'data'", "corrupt"))
case("file-zip-bad-crc", FILES, "'data' with a wrong CRC-32",
     safe_load(with_data(crc=1234)), CheckpointError,
     names=("model.zip", "'data'", "corrupt", "CRC"), fixed=ZIP_TRACEBACK_BUG)
case("file-zip-bad-deflate", FILES, "'data' deflated, its bytes garbage",
     safe_load(with_data(method=8, payload=b"\xff" * 64, size=1000)), CheckpointError,
     names=("model.zip", "'data'", "corrupt"), fixed=ZIP_TRACEBACK_BUG)
case("file-zip-encrypted", FILES, "'data' flagged encrypted",
     lb_folder(with_data(flags=1)), AgentError, names=("model.zip", "'data'", "encrypted"),
     fixed=ZIP_TRACEBACK_BUG)
case("file-zip-method-99", FILES, "'data' with compression method 99 (AES)",
     safe_load(with_data(method=99)), CheckpointError,
     names=("model.zip", "'data'", "compression method", "deflate"), fixed=ZIP_TRACEBACK_BUG)
case("file-zip-many-members", FILES, "model.zip with 302 members",
     safe_load(many_members), CheckpointError, names=("model.zip", "302 members", "256"))
case("file-config-dev-zero", FILES, "config.json a symlink to /dev/zero",
     safe_load(ckpt_config_file("zero", link_to(DEV_ZERO))), CheckpointError,
     names=("config.json", "/dev/zero", "outside its folder"), fixed=CONFIG_READ_BUG)
case("file-lb-config-dev-zero", FILES, "--agent <folder whose config.json links to /dev/zero>",
     lb_folder(ckpt_config_file("zero", link_to(DEV_ZERO))), AgentError,
     names=("config.json", "/dev/zero", "outside its folder"), fixed=CONFIG_READ_BUG)
case("file-lb-config-fifo", FILES, "--agent <folder whose config.json is a FIFO>",
     lb_folder(ckpt_config_file("fifo", fifo)), AgentError,
     names=("config.json", "FIFO", "regular file"), fixed=CONFIG_READ_BUG)
case("file-config-sparse", FILES, "config.json a 4 GiB sparse file",
     safe_load(ckpt_config_file("sparse", sparse_file)), CheckpointError,
     names=("config.json", "4294967296 bytes", "1048576 byte limit"), fixed=CONFIG_READ_BUG)
case("file-config-deep", FILES, "config.json nested 200,000 deep",
     lb_folder(ckpt_config_file("deep", deep_json)), AgentError,
     names=("config.json", "nested 200000 deep", "limit of 64"), fixed=ZIP_TRACEBACK_BUG)
case("file-lb-config-not-utf8", FILES, "--agent <folder whose config.json is not UTF-8>",
     lb_folder(ckpt_config_file("utf8", lambda p: p.write_bytes(b"\xff\xfe{}"))), AgentError,
     names=("config.json", "UTF-8"), fixed=CONFIG_TYPE_BUG)
case("file-lb-config-env-id", FILES, "config.json env_id='this:Foo-v0'",
     not_imported("this", lb_folder(ckpt_config("envid", env_id="this:Foo-v0"))), AgentError,
     names=("config.json", "env_id 'this:Foo-v0'", "Puma560AvoidSelfMotion-v0"), fixed=ENV_ID_BUG)
case("file-config-env-id", FILES, "load_agent, config.json env_id='this:Foo-v0'",
     not_imported("this", safe_load(ckpt_config("envid", env_id="this:Foo-v0"))),
     CheckpointError, names=("config.json", "env_id 'this:Foo-v0'"), fixed=ENV_ID_BUG)
case("file-lb-config-env-kwargs-list", FILES, "config.json env_kwargs=[1, 2]",
     lb_folder(ckpt_config("ekw", env_kwargs=[1, 2])), AgentError,
     names=("config.json", "env_kwargs must be a JSON object"), fixed=CONFIG_TYPE_BUG)
case("file-config-env-kwargs-key", FILES, "config.json env_kwargs={'render_mode': 'human'}",
     safe_load(ckpt_config("ekk", env_kwargs={"render_mode": "human"})), CheckpointError,
     names=("config.json", "'render_mode'", "allowed"))
case("file-config-obs-shape-int", FILES, "config.json observation_shape=30",
     safe_load(ckpt_config("oshape", observation_shape=30)), CheckpointError,
     names=("config.json", "observation_shape must be a list"), fixed=CONFIG_TYPE_BUG)
case("file-data-shape-huge", FILES, "load_agent (no task), observation_space._shape=[1e9]",
     safe_load(ckpt_data("hugeobs", "observation_space", [1_000_000_000])), CheckpointError,
     names=("model.zip", "observation_space._shape", "65536"), fixed=SPACE_SIZE_BUG)
case("file-lb-data-shape-str", FILES, "--agent <model whose observation_space._shape='abc'>",
     lb_folder(ckpt_data("abcobs", "observation_space", "abc")), AgentError,
     names=("model.zip", "observation_space._shape", "'abc'"), fixed=CONFIG_TYPE_BUG)
case("file-config-net-arch-huge", FILES, "config.json policy_kwargs.net_arch=[40000, 40000]",
     safe_load(ckpt_config("bignet", policy_kwargs={"net_arch": [40000, 40000]})),
     CheckpointError, names=("config.json", "parameters", "MAX_POLICY_PARAMETERS"),
     fixed=NET_ARCH_BUG)
case("file-config-net-arch-str", FILES, "config.json policy_kwargs.net_arch=['128']",
     safe_load(ckpt_config("strnet", policy_kwargs={"net_arch": ["128"]})), CheckpointError,
     names=("config.json", "net_arch", "positive integers"))
case("file-lb-config-stochastic-str", FILES, "config.json stochastic='false'",
     lb_folder(ckpt_config("stoch", stochastic="false")), AgentError,
     names=("config.json", "stochastic must be a JSON boolean"), fixed=STOCHASTIC_BUG)
case("file-traj-dev-zero", FILES, "trajectory='/dev/zero'", env_kw(trajectory=DEV_ZERO),
     names=("trajectory file", "/dev/zero", "character device"), fixed=TRAJ_READ_BUG)
case("file-traj-fifo", FILES, "trajectory=<a FIFO>", traj_special(fifo),
     names=("trajectory file", "special.json", "FIFO"), fixed=TRAJ_READ_BUG)
case("file-traj-deep", FILES, "trajectory=<JSON nested 200,000 deep>", traj_special(deep_json),
     names=("trajectory file", "special.json", "nested 200000 deep"), fixed=TRAJ_READ_BUG)
case("file-lb-config-trajectory", FILES, "--agent <config.json env_kwargs.trajectory='/dev/zero'>",
     lb_folder(ckpt_config("trajzero", env_kwargs={"task": "thesis", "trajectory": DEV_ZERO})),
     AgentError, names=("config.json", "trajectory file", "/dev/zero", "character device"),
     fixed=TRAJ_READ_BUG)
case("file-scen-dev-zero", FILES, "--scenario-file /dev/zero", cli("--scenario-file", DEV_ZERO),
     CLIError, names=("rc=2", "scenario file", "/dev/zero", "character device"),
     fixed=SCEN_READ_BUG)
case("file-scen-deep", FILES, "--scenario-file <JSON nested 200,000 deep>",
     scen_special(deep_json), CLIError, names=("rc=2", "scenario file", "nested 200000 deep"),
     fixed=SCEN_READ_BUG)
case("file-evaluate-env-kwarg", FILES, "agents.evaluate <config.json env_kwargs "
     "self_motion_scale=-1>", evaluate_on(ckpt_config(
         "smscale", env_kwargs={"task": "thesis", "self_motion_scale": -1})), CLIError,
     names=("rc=2", "error: ", "self_motion_scale"), fixed=EVALUATE_BUG)
case("file-evaluate-config-dev-zero", FILES, "agents.evaluate <folder whose config.json links to "
     "/dev/zero>", evaluate_on(ckpt_config_file("zero", link_to(DEV_ZERO))), CLIError,
     names=("rc=2", "error: ", "config.json", "outside its folder"), fixed=CONFIG_READ_BUG)

# =========================================================================================
# The tests
# =========================================================================================

def _param(c: Case) -> Any:
    marks = [pytest.mark.xfail(strict=True, reason=c.bug)] if c.bug else []
    return pytest.param(c, id=c.id, marks=marks)


def test_case_ids_are_unique() -> None:
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))


@pytest.mark.parametrize("c", [_param(c) for c in CASES])
def test_bad_input(c: Case, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The row's input gets its documented behaviour and writes nothing."""
    monkeypatch.chdir(tmp_path)  # stray output would land here
    if c.expect is None:
        c.run(tmp_path)
    else:
        with pytest.raises(c.expect) as err:
            c.run(tmp_path)
        # the temporary folder's name contains the case id: do not let it supply the names
        msg = str(err.value).replace(str(tmp_path), "<tmp>")
        assert "Traceback" not in msg, msg
        for piece in c.names:
            assert piece in msg, f"error message does not contain {piece!r}: {msg}"
    new = {f for f in files_under(tmp_path) if f != "in" and not f.startswith("in/")}
    assert not new, f"partial output written: {sorted(new)}"


def test_the_doc_table_lists_every_case() -> None:
    """docs/RELIABILITY.md has one row per case (by id), and states their number."""
    doc = (REPO / "docs" / "RELIABILITY.md").read_text()
    missing = [c.id for c in CASES if f"`{c.id}`" not in doc]
    assert not missing, f"cases missing from docs/RELIABILITY.md: {missing}"
    rows = re.findall(r"^\| `([a-z0-9-]+)` \|", doc, flags=re.M)
    assert sorted(rows) == sorted(c.id for c in CASES), set(rows) ^ {c.id for c in CASES}
    assert f"{len(CASES)} bad-input cases" in doc


def doc_table() -> str:
    """The Markdown table and bug list of docs/RELIABILITY.md (``python -c 'from
    tests.reliability.test_bad_input import doc_table; print(doc_table())'``)."""

    def cell(text: str) -> str:
        return text.replace("|", "\\|")

    bugs: dict[str, str] = {}
    lines = ["| case | surface | input | expected behaviour | status |", "|---|---|---|---|---|"]
    for c in CASES:
        if c.expect is None:
            expected = "accepted, with the behaviour the test asserts"
        else:
            exc = c.expect.__name__ if isinstance(c.expect, type) else "/".join(e.__name__ for e in c.expect)
            expected = f"{exc} naming " + ", ".join(f"`{n}`" for n in c.names) if c.names else exc
        status = "ok"
        key = c.bug or c.fixed
        if key:  # fixed bugs keep their number, so the tags of the open ones stay stable
            tag = bugs.setdefault(key, f"B{len(bugs) + 1}")
            status = f"**xfail {tag}**" if c.bug else f"ok (fixed {tag})"
        lines.append(f"| `{c.id}` | {c.surface} | {cell(c.given)} | {cell(expected)} | {status} |")
    open_bugs = {c.bug for c in CASES if c.bug}
    if open_bugs:
        lines += ["", "Open bugs of the table (each an `xfail(strict=True)` row):", ""]
        lines += [f"* **{tag}** {cell(text)}" for text, tag in bugs.items() if text in open_bugs]
    else:
        lines += ["", "Open bugs of the table: none (no row is xfail'd)."]
    lines += ["", "Fixed bugs of the table (the rows pass; the text is the bug as found):", ""]
    lines += [f"* **{tag}** {cell(text)}" for text, tag in bugs.items() if text not in open_bugs]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- hostile files, from outside
PEAK_RSS_LIMIT_MB = 600
"""Peak resident memory allowed for a CLI refusing a hostile file (the issue's bound is 1 GB;
the refusals measured 150-400 MB, mostly the interpreter, numpy, gymnasium and torch)."""
_MEASURE = (
    "import re, resource, runpy, sys\n"
    "module = sys.argv.pop(1)\n"
    "try:\n"
    "    runpy.run_module(module, run_name='__main__', alter_sys=True)\n"
    "finally:\n"
    "    try:  # this process image's own high-water mark (ru_maxrss keeps the parent's\n"
    "        # across fork + exec on Linux)\n"
    "        status = open('/proc/self/status').read()\n"
    "        peak = int(re.search(r'VmHWM:\\s+(\\d+)', status).group(1)) // 1024\n"
    "    except OSError:\n"
    "        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss // 1024\n"
    "    sys.stderr.write(f'\\nPEAK_RSS_MB {peak}\\n')\n"
)


def _hostile_folder(tmp: Path, kind: str) -> Path:
    if kind == "zip-bomb":
        return zip_bomb()(tmp)
    if kind == "config-dev-zero":
        return ckpt_config_file("zero", link_to(DEV_ZERO))(tmp)
    assert kind == "trajectory-dev-zero"
    return ckpt_config("trajzero", env_kwargs={"task": "thesis", "trajectory": DEV_ZERO})(tmp)


HOSTILE_CLI = [
    ("leaderboard", "zip-bomb", ("model.zip", "'data'", "byte limit")),
    ("leaderboard", "config-dev-zero", ("config.json", "/dev/zero")),
    ("leaderboard", "trajectory-dev-zero", ("trajectory file", "/dev/zero")),
    ("agents.evaluate", "zip-bomb", ("model.zip", "'data'", "byte limit")),
    ("agents.evaluate", "config-dev-zero", ("config.json", "/dev/zero")),
    ("agents.evaluate", "trajectory-dev-zero", ("trajectory file", "/dev/zero")),
]


@pytest.mark.parametrize(
    ("module", "kind", "names"),
    [
        pytest.param(*row, id=f"{row[0]}-{row[1]}",
                     marks=[pytest.mark.slow] if row[1] == "config-dev-zero" else [])
        for row in HOSTILE_CLI
    ],
)
def test_hostile_file_from_the_cli(module: str, kind: str, names: tuple[str, ...],
                                   tmp_path: Path) -> None:
    """The CLI, in a fresh process, refuses a hostile model folder with ``error: ...`` and
    exit status 2, no traceback, within 60 s and with bounded peak memory (issue 18: R1,
    R2). Four of the six run in the default suite, the two config ones are marked slow
    (the in-process rows check them too)."""
    import os
    import subprocess
    import sys

    folder = _hostile_folder(tmp_path, kind)
    if module == "leaderboard":
        argv = [*QUICK, "--agent", str(folder / "model.zip"), "--out", str(tmp_path / "out")]
    else:
        argv = [str(folder), "--plant", "analytic", "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    proc = subprocess.run([sys.executable, "-c", _MEASURE, module, *argv], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=60)
    err = proc.stderr
    assert proc.returncode == 2, err[-3000:]
    assert "error: " in err and "Traceback" not in err, err[-3000:]
    for piece in names:
        assert piece in err, f"{piece!r} not in {err[-2000:]}"
    peak = int(re.search(r"PEAK_RSS_MB (\d+)", err).group(1))  # type: ignore[union-attr]
    assert peak < PEAK_RSS_LIMIT_MB, f"peak RSS {peak} MB"
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def test_json_depth_is_the_parsed_documents_depth() -> None:
    """The linear pre-parse depth scan agrees with the depth of the parsed document
    (counted recursively on the Python objects) on random documents whose strings hold
    brackets, quotes and escapes."""
    from puma_gym.userfiles import json_depth

    def depth(obj: Any) -> int:
        if isinstance(obj, dict):
            return 1 + max((depth(v) for v in obj.values()), default=0)
        if isinstance(obj, list):
            return 1 + max((depth(v) for v in obj), default=0)
        return 0

    rng = np.random.default_rng(18)
    pieces = ["[", "]", "{", "}", '"', "\\", "a", "\\\"", "[[", "\n"]

    def doc(level: int) -> Any:
        kind = rng.integers(0, 4 if level < 12 else 1)
        if kind == 0:
            return "".join(rng.choice(pieces, size=rng.integers(0, 6)))
        if kind == 1:
            return [doc(level + 1) for _ in range(rng.integers(0, 3))]
        if kind == 2:
            return {f"k{i}]": doc(level + 1) for i in range(rng.integers(0, 3))}
        return float(rng.normal())

    for _ in range(300):
        obj = doc(0)
        text = json.dumps(obj, indent=int(rng.integers(0, 2)) or None)
        assert json_depth(text) == depth(obj), text
    assert json_depth('"' + '\\"' * 1000) == 0  # an unclosed string: no bracket counted
