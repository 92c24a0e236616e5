"""Run (resumably) only the reading's cells of ``python -m leaderboard.thesis --reading``.

``python tools/thesis_reading_cells.py [--reading thesis] [--plant analytic] [--out results/thesis]
[--jobs 2]`` fills ``<out>/<reading>/<plant>/`` (rows.csv, traces/) exactly as the
``--reading`` command does, so that the consistent runs and the reading's can run side by side;
``python -m leaderboard.thesis --reading thesis --resume`` then only renders.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from leaderboard.thesis import _reading_runs, thesis_cells  # noqa: E402
from puma_gym.readings import READING_NAMES, Reading  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reading", choices=READING_NAMES[1:], default="thesis")
    ap.add_argument("--plant", choices=("analytic", "mujoco"), default="analytic")
    ap.add_argument("--out", type=Path, default=Path("results/thesis"))
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--agents", default=None, help="comma-separated subset (default: all 28)")
    args = ap.parse_args(argv)
    cells = thesis_cells(args.plant)
    if args.agents:
        wanted = set(args.agents.split(","))
        cells = [c for c in cells if c.agent.name in wanted]
    rows, _ = _reading_runs(cells, Reading.named(args.reading),
                            args.out / args.reading / args.plant, args.jobs, resume=True)
    print(f"{len(rows)} rows in {args.out / args.reading / args.plant}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
