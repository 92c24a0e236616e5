"""The puma-gym benchmark leaderboard: ``python -m leaderboard`` (``make leaderboard``).

Modules: :mod:`~leaderboard.cells` (Scenario, AgentSpec, Cell, CellResult),
:mod:`~leaderboard.registry` (agents), :mod:`~leaderboard.scenarios` (the hashed scenario
set), :mod:`~leaderboard.runner` (process pool / Ray, atomic CSV, resume),
:mod:`~leaderboard.aggregate` (score, rliable IQM + CIs, Pareto), :mod:`~leaderboard.report`
(Markdown, figures, HTML) and ``leaderboard.evaluate.run_cell`` (one episode).
"""

from leaderboard.cells import AgentSpec, Cell, CellResult, Scenario

__all__ = ["AgentSpec", "Cell", "CellResult", "Scenario"]
