"""Evaluation plans: which agents run on which scenarios (``python -m leaderboard --plan``).

A plan is a list of parts; each part pairs a set of agents (registry name patterns) with a
scenario selection (as ``--scenarios``). Within a part an agent only gets the scenarios of
its task (:meth:`leaderboard.cells.AgentSpec.accepts`), as everywhere.

``thesis`` (``make leaderboard``, the published leaderboard):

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

__all__ = ["PlanPart", "PLANS", "DEFAULT_PLAN", "plan_agents"]


@dataclass(frozen=True)
class PlanPart:
    name: str
    agents: tuple[str, ...]
    """Agent name patterns (fnmatch); a pattern matching no agent (``learned/*`` with no
    checkpoint shipped) is allowed."""
    scenarios: str
    """Scenario selection, as ``--scenarios``."""
    description: str = ""


PLANS: dict[str, tuple[PlanPart, ...]] = {
    "thesis": (
        PlanPart(
            "torque",
            tuple(f"{c}/{a}" for c in CONTROLLERS for a in AVOIDANCE_METHODS) + ("trivial/*",),
            "thesis",
            "the 28 thesis baselines and the trivial references on the thesis scenario",
        ),
        PlanPart(
            "self_motion",
            ("learned/*", "reference/*"),
            "thesis-position",
            "the learned residual agents and their references (zero/random self-motion, "
            "repulsive velocity) on the position-task thesis scenario",
        ),
    ),
}
"""The named plans (``--plan NAME``)."""

DEFAULT_PLAN = "thesis"
"""The plan of ``make leaderboard``."""


def plan_agents(part: PlanPart, agents: list[AgentSpec]) -> list[AgentSpec]:
    """The agents of ``agents`` that ``part`` selects, in ``agents``' order."""
    return [a for a in agents if any(fnmatch.fnmatchcase(a.name, p) for p in part.agents)]
