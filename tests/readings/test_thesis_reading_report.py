"""The --reading report of leaderboard.thesis: counts, claims, doc splicing, H5's stretch."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from leaderboard.thesis import _splice, count_within, qualitative_claims
from puma_gym.task.trajectory import FIGURE_2_4_BOX, stretch_to_box, thesis_trajectory


def test_count_within_bounds() -> None:
    cmp = pd.DataFrame({"ratio": [1.0, 2.0, 0.5, 2.01, 0.49, 1.25, 0.8, np.nan, 0.0]})
    assert count_within(cmp) == {"cells": 9, "x2": 5, "x1.25": 3}


def _trace(n: int, tau: float, d: np.ndarray, e: float = 0.0) -> pd.DataFrame:
    t = np.arange(n) * 1e-3
    data = {"t": t, "D2": d, "D3": d}
    for a in "xyz":
        data[f"e_{a}_mm"] = np.full(n, e)
    for a in ("alpha", "beta"):
        data[f"e_{a}_deg"] = np.full(n, e)
    for j in range(1, 7):
        data[f"tau_{j}"] = np.full(n, tau)
    return pd.DataFrame(data)


def _row(err: float, d: float, clear: float) -> dict:
    r = {"status": "ok", "min_D2_m": d, "min_D3_m": d, "min_clearance_m": clear, "final_t_s": 8.0}
    r.update({f"max_e_{a}_mm": err for a in "xyz"})
    return r


def test_claims_can_hold_and_fail() -> None:
    from leaderboard.cells import AVOIDANCE_METHODS, CONTROLLERS

    rows, traces = {}, {}
    d = np.r_[np.full(50, 0.5), np.full(50, 0.35)]
    for c in CONTROLLERS:
        rows[f"{c}/none"] = _row(0.1, 0.32, 0.14)
        rows[f"{c}/repulsive_forces"] = _row(0.1, 0.33, 0.15)
        rows[f"{c}/repulsive_torques"] = _row(0.1, 0.34, 0.16)
        rows[f"{c}/repulsive_velocity"] = _row(0.1, 0.32, 0.14)
        traces[f"{c}/none"] = _trace(100, 1.0, d)
        vel = _trace(100, 1.0, d)
        vel.loc[50:, [f"tau_{j}" for j in range(1, 7)]] = 2.0  # acts only inside D < D0
        traces[f"{c}/repulsive_velocity"] = vel
    for a in AVOIDANCE_METHODS:
        rows[f"smc_mdi2/{a}"] = _row(0.09, rows[f"smc_mdi2/{a}"]["min_D2_m"], rows[f"smc_mdi2/{a}"]["min_clearance_m"])
        traces[f"casif2/{a}"] = _trace(1000, 1.0, np.full(1000, 0.5), e=0.01)
    got = {c["claim"]: c["holds"] for c in qualitative_claims(rows, traces)}
    assert got["methods 1-2 move the links away with tracking unchanged"] == "yes"
    assert got["repulsive torques give the largest clearance"] == "yes"
    assert got["repulsive velocity acts only when needed"] == "yes"
    assert got["MDI2 better than MDI1"] == "yes"
    assert got["MDD2 better than MDD1"] == "no"  # equal errors: not better
    assert got["avoidance improves MDD1"] == "no"
    # constant errors: the position error does not vanish at the end either
    assert got["CASIF2: small permanent alpha/beta error at the end of the cycle (position errors gone)"] == "no"
    # an inert method 3 is reported as vacuous, not as holding
    for c in CONTROLLERS:
        traces[f"{c}/repulsive_velocity"] = traces[f"{c}/none"]
    got = {c["claim"]: c["holds"] for c in qualitative_claims(rows, traces)}
    assert got["repulsive velocity acts only when needed"] == "vacuous (no effect)"


def test_splice_replaces_only_its_section(tmp_path: Path) -> None:
    doc = tmp_path / "T.md"
    doc.write_text("# default\n\ntable\n")
    sec = "<!-- reading:thesis -->\nA\n<!-- /reading:thesis -->\n"
    _splice(doc, "thesis", sec)
    assert doc.read_text() == "# default\n\ntable\n\n" + sec
    _splice(doc, "thesis", sec.replace("A", "B"))
    assert doc.read_text() == "# default\n\ntable\n\n" + sec.replace("A", "B")


def test_stretch_to_box_fills_the_figure_box() -> None:
    traj = stretch_to_box(thesis_trajectory())
    xyz = np.asarray(traj.to_dict()["position"]["xyz"])
    np.testing.assert_allclose(xyz.min(axis=0), [b[0] for b in FIGURE_2_4_BOX], atol=1e-12)
    np.testing.assert_allclose(xyz.max(axis=0), [b[1] for b in FIGURE_2_4_BOX], atol=1e-12)
    with pytest.raises(ValueError, match="box must be"):
        stretch_to_box(thesis_trajectory(), ((0, 1), (0, 1)))
