"""Evaluation plans: which agents run on which scenarios (``python -m leaderboard --plan``).

A plan is a list of parts; each part pairs a set of agents (registry name patterns) with a
scenario selection (as ``--scenarios``). Within a part an agent only gets the scenarios of
its task (:meth:`leaderboard.cells.AgentSpec.accepts`), as everywhere.

``tiers`` (``make leaderboard``, the published leaderboard; issue 14):

* ``thesis_tables``: the 28 thesis baselines on the version-1 ``thesis`` scenario, MuJoCo
  plant (the thesis's tables section, exactly as in plan ``thesis``);
* ``thesis_task``: the 28 baselines and the trivial references ``trivial/*`` on every
  thesis-task scenario of the version-2 tier set (``leaderboard/scenarios_v2.json``, all
  its tiers, selected by tier: a tier added to the set joins without a code change),
  analytic plant (the batched compiled env, :mod:`leaderboard.batched`);
* ``position_task``: the learned residual agents ``learned/*`` (whatever
  ``agents/checkpoints/`` holds) and the references ``reference/*`` (zero / random
  self-motion, repulsive velocity, the planner's proofs ``reference/planned_self_motion``)
  on every position-task scenario of the tier set, analytic plant.

``thesis`` (the published leaderboard before issue 14, kept unchanged):

* ``torque``: the 28 thesis baselines and the trivial references ``trivial/*`` on the
  ``thesis`` scenario (the thesis's tables);
* ``self_motion``: the shipped learned residual agents ``learned/*`` and their references
  ``reference/*`` (zero and random self-motion, thesis repulsive velocity with a zero
  learned action, all in the learned agents' env and interface) on ``thesis-position``,
  the thesis conditions with the position task the residual agents are trained on.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass

from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS, AgentSpec

__all__ = ["PlanPart", "PLANS", "DEFAULT_PLAN", "TIER_PREFIX", "BASELINES", "plan_agents"]


@dataclass(frozen=True)
class PlanPart:
    name: str
    agents: tuple[str, ...]
    """Agent name patterns (fnmatch); a pattern matching no agent (``learned/*`` with no
    checkpoint shipped) is allowed."""
    scenarios: str
    """Scenario selection: as ``--scenarios`` (version-1 set), or ``tiers:NAMES`` (tier
    names of the version-2 set, comma-separated, or ``tiers:*`` for every tier)."""
    description: str = ""
    plant: str | None = None
    """Plant of the part's scenarios (None: ``--plant``)."""
    tasks: tuple[str, ...] | None = None
    """Only the scenarios of these task variants (None: every task an agent accepts)."""

    @property
    def tiers(self) -> tuple[str, ...] | None:
        """The tier names of a ``tiers:`` selection (``("*",)`` for all), else None."""
        if not self.scenarios.startswith(TIER_PREFIX):
            return None
        return tuple(t.strip() for t in self.scenarios[len(TIER_PREFIX) :].split(",") if t.strip())


TIER_PREFIX = "tiers:"

BASELINES: tuple[str, ...] = tuple(f"{c}/{a}" for c in CONTROLLERS for a in AVOIDANCE_METHODS)
"""The 28 thesis baselines (controller x avoidance)."""

THESIS_PLAN_REFERENCES: tuple[str, ...] = (
    "reference/zero_self_motion",
    "reference/random_self_motion",
    "reference/repulsive_velocity_self_motion",
)
"""The references of plan ``thesis`` (named: a reference registered later, such as
``reference/planned_self_motion``, does not change that plan's CSV)."""

PLANS: dict[str, tuple[PlanPart, ...]] = {
    "tiers": (
        PlanPart(
            "thesis_tables",
            BASELINES,
            "thesis",
            "the 28 thesis baselines on the thesis scenario, MuJoCo (the thesis's tables)",
            plant="mujoco",
        ),
        PlanPart(
            "thesis_task",
            BASELINES + ("trivial/*",),
            TIER_PREFIX + "*",
            "the 28 thesis baselines and the trivial references on every thesis-task "
            "scenario of the tier set (analytic plant)",
            plant="analytic",
            tasks=("thesis",),
        ),
        PlanPart(
            "position_task",
            ("learned/*", "reference/*"),
            TIER_PREFIX + "*",
            "the learned residual agents and their references (zero/random self-motion, "
            "repulsive velocity, planned self-motion) on every position-task scenario of the "
            "tier set (analytic plant)",
            plant="analytic",
            tasks=("position",),
        ),
    ),
    "thesis": (
        PlanPart(
            "torque",
            BASELINES + ("trivial/*",),
            "thesis",
            "the 28 thesis baselines and the trivial references on the thesis scenario",
        ),
        PlanPart(
            "self_motion",
            ("learned/*", *THESIS_PLAN_REFERENCES),
            "thesis-position",
            "the learned residual agents and their references (zero/random self-motion, "
            "repulsive velocity) on the position-task thesis scenario",
        ),
    ),
}
"""The named plans (``--plan NAME``)."""

DEFAULT_PLAN = "tiers"
"""The plan of ``make leaderboard``."""


def plan_agents(part: PlanPart, agents: list[AgentSpec]) -> list[AgentSpec]:
    """The agents of ``agents`` that ``part`` selects, in ``agents``' order."""
    return [a for a in agents if any(fnmatch.fnmatchcase(a.name, p) for p in part.agents)]
