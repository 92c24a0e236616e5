"""The batched vector env gives the rollouts of N single envs (analytic plant).

Reference: ``gymnasium.vector.SyncVectorEnv`` over N ``Puma560AvoidEnv(plant="analytic")``
with the same kwargs, seeds and actions; compared: observations, rewards, terminations,
truncations and every info key (values, dtypes, masks), including autoresets, collision,
tracking and divergence terminations.

Tolerance (``RTOL = 1e-9``, ``ATOL = 1e-10``): the batched code evaluates the same
closed forms with other associations of the floating-point sums (matrix products over
monomial tables, an adjugate instead of a Cholesky solve), so single operations differ in
the last bits (~1e-16 relative). The observation divides task errors by 1e-3 m and 1e-2
rad, which turns an ulp of a 0.5 m position (1e-16 m) into ~1e-13, and the dynamics
propagate differences over a few hundred steps without amplifying them much (measured:
max |difference| ~2e-13 in the observations, ~1e-15 in q, qd); 1e-10 / 1e-9 keeps three
orders of margin while any real discrepancy (a wrong term, a missed reset, a draw out of
order) shows at 1e-6 or above.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import baselines
from puma_gym.envs import puma560_avoid as single_env
from puma_gym.envs.batched import BatchedPuma560AvoidEnv
from puma_gym.envs.batched_sb3 import BatchedSB3VecEnv
from puma_gym.envs.puma560_avoid import Puma560AvoidEnv
from puma_gym.fast.batch import ENV_LAYOUT
from puma_gym.plant.analytic_plant import AnalyticPlant
from puma_gym.plant.base import PlantDiverged
from puma_gym.robot.ik import branch_of
from puma_gym.robot.kinematics import euler_zyz, frames, joint_origins
from puma_gym.robot.params import LINK_CAPSULE_RADIUS, OBSTACLE_RADIUS
from puma_gym.task.trajectory import Trajectory
from tests.envs._helpers import short_trajectory

RTOL = 1e-9
ATOL = 1e-10
TORQUE_KEYS = ("tau", "tau_cmd", "inner_max_abs_tau", "inner_abs_dtau_sum")
ATOL_TORQUE_SELF_MOTION = 1e-7  # N m, see test_self_motion_rollouts_match_single_envs

RANDOMISED: dict[str, Any] = {
    "mismatch": 0.2,
    "payload_range": (100.0, 300.0),
    "obstacle_offset_range": (0.05, 0.05, 0.05),
    "obstacle_radius_range": (0.08, 0.12),  # the radius is drawn last
}


def assert_same(actual: Any, desired: Any, path: str = "", atol_torque: float = ATOL) -> None:
    """Recursive comparison of gymnasium vector outputs (dicts of arrays with masks)."""
    if isinstance(desired, tuple):
        assert isinstance(actual, tuple) and len(actual) == len(desired), path
        for j, (a, d) in enumerate(zip(actual, desired, strict=True)):
            assert_same(a, d, f"{path}[{j}]", atol_torque)
        return
    if isinstance(desired, dict):
        assert isinstance(actual, dict), path
        assert set(actual) == set(desired), f"{path}: keys differ {set(actual) ^ set(desired)}"
        for key in desired:
            assert_same(actual[key], desired[key], f"{path}/{key}", atol_torque)
        return
    a, d = np.asarray(actual), np.asarray(desired)
    assert a.shape == d.shape, f"{path}: shape {a.shape} != {d.shape}"
    assert a.dtype == d.dtype, f"{path}: dtype {a.dtype} != {d.dtype}"
    if d.dtype.kind == "f":
        atol = atol_torque if path.rsplit("/", 1)[-1] in TORQUE_KEYS else ATOL
        np.testing.assert_allclose(a, d, rtol=RTOL, atol=atol, err_msg=path)
    elif d.dtype == object:
        for x, y in zip(a.ravel(), d.ravel(), strict=True):
            if isinstance(y, np.ndarray):
                np.testing.assert_allclose(x, y, rtol=RTOL, atol=ATOL, err_msg=path)
            else:
                assert x == y, f"{path}: {x!r} != {y!r}"
    else:
        np.testing.assert_array_equal(a, d, err_msg=path)


def reference(n: int, autoreset_mode: AutoresetMode = AutoresetMode.NEXT_STEP, **kw: Any):
    return gym.vector.SyncVectorEnv(
        [lambda: Puma560AvoidEnv(plant="analytic", **kw) for _ in range(n)],
        autoreset_mode=autoreset_mode,
    )


def assert_step(batched: Any, ref: Any, t: int, atol_torque: float = ATOL) -> None:
    for name, a, d in zip(("obs", "reward", "terminated", "truncated"), batched, ref, strict=False):
        assert_same(a, d, f"step {t} {name}")
    assert_same(batched[4], ref[4], f"step {t} info", atol_torque)


# ------------------------------------------------------------------ rollouts
def _policies(n: int) -> list[Any]:
    return [baselines.make("computed_torque") for _ in range(n)]


def test_torque_rollouts_match_single_envs() -> None:
    """Randomised scenarios; env 0..1 follow a tracking controller (long episodes, plus
    noise), env 2 takes random actions (short episodes ending in "tracking" and autoresets)."""
    n, steps = 3, 200
    ref = reference(n, **RANDOMISED)
    env = BatchedPuma560AvoidEnv(n, **RANDOMISED)
    assert env.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    obs_r, info_r = ref.reset(seed=7)
    obs_b, info_b = env.reset(seed=7)
    assert_same(obs_b, obs_r, "reset obs")
    assert_same(info_b, info_r, "reset info")
    pols = _policies(n)
    fresh = [True] * n
    rng = np.random.default_rng(3)
    ends = {"tracking": 0, "autoreset": 0}
    for t in range(steps):
        actions = rng.uniform(-1.2, 1.2, (n, 6))  # beyond [-1, 1]: clipped
        actions[2:] += 1.0  # biased: the random env leaves its path fast (short episodes)
        for i in range(2):
            if fresh[i]:
                pols[i].reset()
                fresh[i] = False
            actions[i] = pols[i].predict(obs_r[i])[0] + rng.normal(0.0, 0.01, 6)
        out_r = ref.step(actions)
        out_b = env.step(actions)
        assert_step(out_b, out_r, t)
        obs_r = out_r[0]
        done = out_r[2] | out_r[3]
        for i in np.flatnonzero(done):
            fresh[i] = True
        ends["tracking"] += int(np.sum(out_r[4]["termination"] == "tracking"))
        ends["autoreset"] += int(np.sum(out_r[4]["inner_steps"] == 0))
    assert ends["tracking"] >= 2 and ends["autoreset"] >= 2  # the autoreset path ran


@pytest.mark.parametrize(("task", "repeat"), [("vertical_free", 1), ("position", 3)])
def test_other_tasks_and_action_repeat_match(task: str, repeat: int) -> None:
    """Other task definitions, and several inner steps per env.step (the last env.step of
    an episode stops at the trajectory's end: 0.05 s is not a multiple of 3 ms)."""
    n = 2
    kw = {"task": task, "action_repeat": repeat, "trajectory": short_trajectory(0.05)}
    ref = reference(n, **kw, **RANDOMISED)
    env = BatchedPuma560AvoidEnv(n, **kw, **RANDOMISED)
    assert_same(env.reset(seed=2), ref.reset(seed=2))
    rng = np.random.default_rng(4)
    ends = 0
    for t in range(60):
        actions = rng.uniform(-0.5, 0.5, (n, 6))
        actions[:, 1] += 0.3
        out_r = ref.step(actions)
        assert_step(env.step(actions), out_r, t)
        ends += int(np.sum(out_r[2] | out_r[3]))
    assert ends >= n


@pytest.mark.parametrize(
    ("task", "hold"),
    [("thesis", "zero_order"), ("position", "zero_order"), ("position", "first_order")],
)
def test_self_motion_rollouts_match_single_envs(task: str, hold: str) -> None:
    """The RL residual's configuration (smc_mdi1, CLIK reference, no avoidance, action
    projected on the null space; "position" is the agents' training task, "thesis" their
    evaluation task), randomised scenarios, a 0.12 s trajectory so that episodes truncate
    and autoreset; env 0 takes zero actions (the pure baseline).

    Torques get a looser absolute tolerance (1e-7 N m): inside its boundary layer the
    SMC's switching term has a gain c a_ii / dt ~ 3e3 N m per rad/s on the sliding
    variable, and the joint reference comes from solves with J J^T (condition number up
    to ~1e6: the wrist columns of the position rows scale with the 5.6 cm tool), so
    reference differences of ~1e-13 rad/s show as ~1e-9 N m (measured <= 2e-9 over 1000
    inner steps); every other quantity keeps the default tolerance. For the position task
    the reference's null-space term uses Jdot^T y, which the single env takes by a central
    difference of J and the batched stack exactly (they agree to ~1e-10 relative, below
    these tolerances).
    """
    n, steps = 3, 30
    kw = {"action_mode": "self_motion", "task": task, "trajectory": short_trajectory(0.12)}
    kw.update(RANDOMISED, self_motion_hold=hold)
    ref = reference(n, **kw)
    env = BatchedPuma560AvoidEnv(n, **kw)
    assert env.action_repeat == 10
    assert_same(env.reset(seed=4), ref.reset(seed=4))
    rng = np.random.default_rng(2)
    truncations = 0
    for t in range(steps):
        actions = rng.uniform(-1.0, 1.0, (n, 6))
        actions[0] = 0.0
        out_r = ref.step(actions)
        out_b = env.step(actions)
        assert_step(out_b, out_r, t, ATOL_TORQUE_SELF_MOTION)
        truncations += int(out_r[3].sum())
        assert np.all(out_r[4]["self_motion"][0] == 0.0)
    assert truncations >= n


def _held_pose_trajectory(duration: float = 0.3) -> Trajectory:
    """The tool pose of an extended arm (q = (-1.2, -0.5, 0.3, 0.3, 0.9, 0.2) rad), held:
    a start posture independent of the thesis trajectory data, with room beside link 3."""
    q = np.array([-1.2, -0.5, 0.3, 0.3, 0.9, 0.2])
    fr = frames(q)
    x = fr[7, :3, 3].tolist()
    a, b, g = (float(v) for v in euler_zyz(fr[7]))
    return Trajectory(
        duration,
        [0.0, duration],
        [x, x],
        alpha=([0.0], [a]),
        beta=([0.0], [b]),
        gamma=([0.0], [g]),
        description="test: held pose of an extended arm",
        ik_branch=branch_of(q).code,
    )


def _obstacle_by_link3(q0: np.ndarray, gap: float) -> tuple[np.ndarray, float]:
    """A sphere centre beside link 3 at q0, ``gap`` m from its capsule, on the side that a
    joint-1 rotation of sign ``s`` moves the link towards; returns (centre, s). The first
    candidate that the env accepts (outside the base, off the start posture) is used."""
    o = joint_origins(q0)
    for frac in (0.5, 0.75, 0.9, 0.3):
        point = o[3] + frac * (o[4] - o[3])
        tangent = np.array([-point[1], point[0], 0.0])
        tangent /= np.linalg.norm(tangent)
        for sign in (1.0, -1.0):
            centre = point + sign * tangent * (LINK_CAPSULE_RADIUS[3] + OBSTACLE_RADIUS + gap)
            if single_env.obstacle_placement_problem(centre, OBSTACLE_RADIUS, q0) is None:
                return centre, sign
    raise AssertionError("no obstacle placement beside link 3 at q0")


def test_collision_tracking_and_divergence_match(monkeypatch: pytest.MonkeyPatch) -> None:
    """env 0 drives link 3 into the obstacle ("collision"), env 1's plant diverges at its
    4th step (fault injected into both implementations: the single plant raises, the
    batched plant's model gets a NaN inertia scale; "diverged", penalty, last finite
    state), env 2 falls ("tracking"); then every env autoresets (which restores the
    batched env's plant parameters) and goes on."""
    n = 3
    kw = {"trajectory": _held_pose_trajectory(0.3), "payload": 0.0}
    probe = Puma560AvoidEnv(plant="analytic", **kw)
    probe.reset(seed=0)
    centre, sign = _obstacle_by_link3(probe.plant.q, 0.01)
    ref = reference(n, **kw)
    env = BatchedPuma560AvoidEnv(n, **kw)
    options = {"obstacle_centre": centre}
    assert_same(env.reset(seed=1, options=options), ref.reset(seed=1, options=options))

    # fault injection: the 4th plant step of env 1 diverges
    calls = {"single": 0}
    plant = ref.envs[1].unwrapped.plant
    real_step = plant.step

    def faulty_step(tau: np.ndarray) -> None:
        calls["single"] += 1
        if calls["single"] == 4:
            plant.diverged = True
            raise PlantDiverged("injected")
        real_step(tau)

    monkeypatch.setattr(plant, "step", faulty_step)
    push = np.zeros((n, 6))
    push[0, 0] = sign  # joint 1 towards the obstacle
    push[1, 1] = 0.3
    push[2, 2] = 1.0  # joint 3 away from the obstacle: "tracking"
    seen: set[str] = set()
    for t in range(70):
        if t == 3:  # batched: a NaN inertia scale makes env 1's RK4 fail (A(q) not SPD)
            env._kernel.envp[1, ENV_LAYOUT.at.PLANT] = math.nan
        out_r = ref.step(push)
        out_b = env.step(push)
        assert_step(out_b, out_r, t)
        seen |= {x for x in out_r[4]["termination"] if x is not None}
    assert {"collision", "diverged", "tracking"} <= seen


def test_real_divergence_is_detected_and_state_kept() -> None:
    """A joint state from which the scalar plant diverges in one step (Coriolis blow-up):
    the batched env reports "diverged" for that env only, the penalty, and keeps the last
    finite state."""
    kw = {"trajectory": short_trajectory(0.3)}
    env = BatchedPuma560AvoidEnv(2, **kw)
    _, info = env.reset(seed=0)
    q0 = info["q"][0]
    qd_bad = None
    for speed in (3e3, 6e3, 9e3):
        for joints in ((1,), (0, 1, 2), (1, 2)):
            qd = np.zeros(6)
            qd[list(joints)] = speed
            plant = AnalyticPlant(payload=info["payload"][0])
            plant.reset(q0, qd)
            try:
                plant.step(np.zeros(6))
            except PlantDiverged:
                qd_bad = qd
                break
        if qd_bad is not None:
            break
    assert qd_bad is not None, "no diverging state found"
    qd = np.zeros((2, 6))
    qd[0] = qd_bad
    obs0 = env.set_state(info["q"], qd)
    obs, reward, terminated, truncated, info = env.step(np.zeros((2, 6)))
    assert terminated.tolist() == [True, False]
    assert info["termination"][0] == "diverged" and info["diverged"].tolist() == [True, False]
    assert reward[0] == -100.0 and info["inner_steps"][0] == 0
    np.testing.assert_array_equal(obs[0], obs0[0])  # the last finite state
    assert np.all(np.isfinite(obs))


def test_same_step_autoreset_matches() -> None:
    n = 2
    mode = AutoresetMode.SAME_STEP
    ref = reference(n, autoreset_mode=mode, **RANDOMISED)
    env = BatchedPuma560AvoidEnv(n, autoreset_mode=mode, **RANDOMISED)
    assert env.metadata["autoreset_mode"] is mode
    assert_same(env.reset(seed=11), ref.reset(seed=11))
    rng = np.random.default_rng(5)
    finals = 0
    for t in range(150):
        actions = rng.uniform(-1, 1, (n, 6)) + 1.0  # biased: short episodes, several resets
        out_r = ref.step(actions)
        out_b = env.step(actions)
        assert_step(out_b, out_r, t)
        finals += int("final_obs" in out_r[4])
    assert finals >= 2


def test_reset_seeds_options_and_mask() -> None:
    n = 3
    ref = reference(n, **RANDOMISED)
    env = BatchedPuma560AvoidEnv(n, **RANDOMISED)
    seeds = [5, None, 9]
    assert_same(env.reset(seed=[1, 2, 3]), ref.reset(seed=[1, 2, 3]))
    mask = np.array([True, False, True])
    options = {"payload": 120.0, "reset_mask": mask}
    assert_same(
        env.reset(seed=seeds, options=dict(options)), ref.reset(seed=seeds, options=dict(options))
    )
    with pytest.raises(ValueError, match="unknown keys"):
        env.reset(options={"payloads": 1.0})
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((n + 1, 6)))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full((n, 6), np.nan))


def test_bad_actions_leave_the_envs_as_they_were() -> None:
    """A rejected action (NaN in one env, a wrong dtype) is refused before any env moves or
    an pending autoreset runs: the next valid steps equal SyncVectorEnv's, which never saw
    the bad ones; integer actions are real actions (as the single env's)."""
    n = 3
    ref = reference(n, **RANDOMISED)
    env = BatchedPuma560AvoidEnv(n, **RANDOMISED)
    assert_same(env.reset(seed=4), ref.reset(seed=4))
    bad = np.zeros((n, 6))
    bad[1, 2] = np.nan
    rng = np.random.default_rng(0)
    ran_autoreset = False
    for t in range(300):
        if ran_autoreset:
            break
        actions = rng.uniform(-0.2, 0.2, (n, 6))
        actions[2] = 1.0  # env 2 leaves its path at full torque (episodes end: autoresets)
        with pytest.raises(ValueError, match=r"finite \(envs \[1\]\)"):
            env.step(bad)
        with pytest.raises(ValueError, match="real numbers"):
            env.step(np.zeros((n, 6), dtype=bool))
        out_r = ref.step(actions)
        assert_step(env.step(actions), out_r, t)
        ran_autoreset |= bool(np.any(out_r[4]["inner_steps"] == 0))
    assert ran_autoreset  # a bad action arrived while an autoreset was pending
    ints = np.ones((n, 6), dtype=np.int32)
    assert_step(env.step(ints), ref.step(ints.astype(np.float64)), t + 1)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_copied_env_steps_and_resets_as_the_original(how: str) -> None:
    """The bound compiled calls are not copied but re-made, and the scenario buffer the info
    reads is the one the copy's resets write: a copy taken mid-episode steps, and resets
    to new scenarios, as the original (a review found the copy's info keeping the old
    scenario's payload, mismatch and obstacle)."""
    import copy
    import pickle

    env = BatchedPuma560AvoidEnv(3, **RANDOMISED)
    env.reset(seed=2)
    env.step(np.full((3, 6), 0.2))
    clone = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    for k in range(3):
        a = np.full((3, 6), 0.1 * k)
        assert_same(clone.step(a), env.step(a), f"step {k}")
    assert_same(clone.reset(seed=11), env.reset(seed=11), "reset")
    assert_same(clone.step(np.zeros((3, 6))), env.step(np.zeros((3, 6))), "after reset")


def test_unsupported_configurations_raise() -> None:
    with pytest.raises(NotImplementedError):
        BatchedPuma560AvoidEnv(2, plant="mujoco", render_mode="rgb_array")
    with pytest.raises(NotImplementedError):
        BatchedPuma560AvoidEnv(2, plant="mujoco", reading="thesis")
    with pytest.raises(ValueError, match="unknown keyword"):
        BatchedPuma560AvoidEnv(2, not_a_kwarg=1)


# ------------------------------------------------------------------ SB3 adapter
def test_sb3_adapter_steps_resets_and_trains() -> None:
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecMonitor

    venv = BatchedSB3VecEnv(num_envs=4, trajectory=short_trajectory(0.05))
    venv.seed(3)
    obs = venv.reset()
    assert obs.shape == (4, 36)
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(60):
        obs, reward, done, infos = venv.step(rng.uniform(-1, 1, (4, 6)).astype(np.float32))
        assert obs.shape == (4, 36) and reward.shape == (4,) and len(infos) == 4
        for i in np.flatnonzero(done):
            dones += 1
            assert infos[i]["terminal_observation"].shape == (36,)
            assert "TimeLimit.truncated" in infos[i] and "cost" in infos[i]
    assert dones > 0
    model = PPO("MlpPolicy", VecMonitor(venv), n_steps=16, batch_size=32, n_epochs=1, seed=0)
    model.learn(total_timesteps=64)


def test_euler_singular_state_raises_as_the_single_env() -> None:
    """The kernel's failed error rate (sin(beta) = 0) surfaces as the single env's
    EulerSingularityError, naming the env."""
    from puma_gym.robot.kinematics import EULER_SINGULARITY_TOL, EulerSingularityError

    q_sing = np.zeros(6)  # the approach vector vertical: beta = 0
    z = frames(q_sing)[7, :3, 2]
    assert np.hypot(z[0], z[1]) < EULER_SINGULARITY_TOL
    env = BatchedPuma560AvoidEnv(2, trajectory=short_trajectory(0.05))
    _, info = env.reset(seed=0)
    q = info["q"].copy()
    q[1] = q_sing
    with pytest.raises(EulerSingularityError, match=r"envs \[1\]"):
        env.set_state(q, np.zeros((2, 6)))


@pytest.mark.parametrize("mode", ["torque", "self_motion"])
def test_parallel_driver_equals_the_serial_one(mode: str) -> None:
    """From PARALLEL_MIN_ENVS envs on, the kernel runs the envs in a numba prange; each env's
    arithmetic is the same function as on the serial driver (which the rollouts above
    compare with single envs), so the results are bitwise equal, autoresets included."""
    from puma_gym.fast import _batch

    n = _batch.PARALLEL_MIN_ENVS
    kw: dict[str, Any] = {"trajectory": short_trajectory(0.05), **RANDOMISED}
    if mode == "self_motion":
        kw["action_mode"] = "self_motion"
    par = BatchedPuma560AvoidEnv(n, **kw)
    ser = BatchedPuma560AvoidEnv(n, **kw)
    assert par._kernel._step_fn is _batch.batch_step
    ser._kernel._step_fn = _batch.batch_step_serial
    np.testing.assert_array_equal(par.reset(seed=3)[0], ser.reset(seed=3)[0])
    rng = np.random.default_rng(8)
    for _ in range(25):
        actions = rng.uniform(-1.0, 1.0, (n, 6))
        out_p, out_s = par.step(actions), ser.step(actions)
        for a, b in zip(out_p[:4], out_s[:4], strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(out_p[4]["tau"], out_s[4]["tau"])
