"""``python -m leaderboard.evaluate MODEL``: a checkpoint on the leaderboard's scenarios.

The table moved here from ``agents.evaluate`` (agents does not import leaderboard). The
episode itself is :func:`puma_gym.rollout.run_episode` (tested with the env); here the
wiring: which scenarios, how each env is built, which columns a row has.
"""

from __future__ import annotations

from pathlib import Path

import pytest

import leaderboard.evaluate as lbe
from agents.loading import load_agent
from leaderboard.cells import IDENTITY_COLUMNS, METRIC_COLUMNS
from leaderboard.scenarios import load_scenarios
from puma_gym.rollout import Episode

SHIPPED = Path(__file__).resolve().parents[2] / "agents" / "checkpoints" / "sac_redundant_s0"


class _Recorder:
    def summary(self) -> dict[str, float]:
        row = {c: 0.0 for c in METRIC_COLUMNS}
        row.update({f"max_e_{a}_mm": 1.0 for a in "xyz"})
        row.update({f"max_tau_{j}_ratio": 0.1 * j for j in range(1, 7)})
        return row


def test_agent_rows_build_each_env_as_a_cell(monkeypatch: pytest.MonkeyPatch) -> None:
    agent = load_agent(SHIPPED)
    built: list[tuple[str, dict]] = []

    def fake_episode(env, policy, seed, **kw):  # noqa: ANN001, ANN003
        built.append((env.spec.id, dict(env.spec.kwargs)))
        assert policy is agent and seed == 3
        return Episode(_Recorder(), 1, 1, 0.0, 0.0)

    monkeypatch.setattr(lbe, "run_episode", fake_episode)
    rows = lbe.agent_rows(agent, plant="analytic", seed=3)
    expected = [s for s in load_scenarios().scenarios if s.task == agent.task]
    assert len(rows) == len(expected) > 0
    assert [r["scenario"] for r in rows] == [s.name for s in expected]
    for row, (env_id, kwargs) in zip(rows, built, strict=True):
        assert env_id == agent.env_id and kwargs["plant"] == "analytic"
        assert set(IDENTITY_COLUMNS) <= set(row) and row["status"] == "ok"
        assert row["agent"] == f"user:{SHIPPED.name}" and row["seed"] == 3
        assert row["max_pos_err_mm"] == 1.0 and row["max_tau_ratio"] == pytest.approx(0.6)


def test_the_cli_is_the_leaderboards_and_agents_evaluate_has_no_leaderboard_set() -> None:
    args = lbe.build_parser().parse_args([str(SHIPPED), "--references", "--plant", "analytic"])
    assert args.references and args.plant == "analytic"
    from agents.evaluate import build_parser

    with pytest.raises(SystemExit):
        build_parser().parse_args([str(SHIPPED), "--scenarios", "leaderboard"])
