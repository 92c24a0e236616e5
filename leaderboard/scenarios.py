"""The leaderboard's scenario set: the thesis scenario plus a fixed, hashed evaluation set.

The set lives in ``leaderboard/scenarios.json`` and is verified on every load:

* the file embeds the SHA-256 of its own content (``sha256``: canonical JSON of the document
  without that key, ``json.dumps(sort_keys=True, separators=(",", ":"))``), so an edited or
  truncated file is rejected;
* the shipped file must also have the hash pinned here (:data:`PINNED_SHA256`), so a
  changed scenario set is a deliberate, versioned change. The hash is printed in the
  results (``leaderboard.json``, ``LEADERBOARD.md``), so rows are comparable across versions.

Scenarios
---------
``nominal`` group (deterministic): ``thesis`` (the thesis scenario: thesis task, the obstacle
at the thesis centre, the payload of the controller's own thesis test, 310 / 315 / 250 N,
no model mismatch), and the same conditions with the other task variants,
``thesis-vertical_free`` and ``thesis-position``.

``eval`` group: :data:`N_PER_TASK` scenarios per task variant, drawn once with
``numpy.random.default_rng(GENERATION_SEED)`` from :data:`RANGES`:

* obstacle centre: the thesis centre plus a uniform offset in [-h, h] per axis (m);
* payload: uniform (N), the same for every controller (rounded to 1 N);
* model mismatch: the relative range r, uniform (rounded to 0.01); the per-episode
  mass/friction/payload factors in [1-r, 1+r] are drawn by the env from the cell's seed.

Regenerate with ``python -m leaderboard.scenarios --write`` (then update the pin it prints).
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from leaderboard.cells import GROUPS, TASKS, Scenario
from puma_gym.robot import params
from puma_gym.userfiles import read_user_json

__all__ = [
    "SCENARIO_FILE",
    "MAX_FILE_BYTES",
    "GENERATION_SEED",
    "N_PER_TASK",
    "RANGES",
    "PINNED_SHA256",
    "ScenarioSet",
    "ScenarioFileError",
    "generate_document",
    "load_scenarios",
    "select_scenarios",
    "content_hash",
]

SCENARIO_FILE = Path(__file__).with_name("scenarios.json")
FORMAT = "puma-gym-scenarios/1"
GENERATION_SEED = 560
N_PER_TASK = 2
RANGES: dict[str, Any] = {
    "obstacle_offset_m": [0.05, 0.05, 0.05],
    "payload_N": [150.0, 315.0],
    "mismatch": [0.0, 0.2],
}
"""Documented ranges of the evaluation set (see the module docstring)."""

MAX_FILE_BYTES = 4 * 1024 * 1024
"""Largest scenario file read (bytes), checked before it is read (``puma_gym.userfiles``;
the shipped file is under 5 KB)."""

PINNED_SHA256 = "4eb8cfcba007dd2a86e49783a65fdf1dbb3fb557df75707a83fc02daeaf8db74"
"""SHA-256 of the shipped ``scenarios.json`` content (see :func:`content_hash`)."""


class ScenarioFileError(ValueError):
    """A scenario file that is missing, malformed, or whose hash does not match."""


def content_hash(document: dict[str, Any]) -> str:
    """SHA-256 (hex) of ``document`` without its ``sha256`` key, as canonical JSON."""
    body = {k: v for k, v in document.items() if k != "sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("ascii")).hexdigest()


def _nominal_scenarios() -> list[Scenario]:
    centre = tuple(float(v) for v in params.OBSTACLE_CENTRE)
    out = [
        Scenario(
            name="thesis",
            task="thesis",
            obstacle_centre=centre,  # type: ignore[arg-type]
            payload=None,
            mismatch=0.0,
            group="nominal",
            description="The thesis scenario: thesis task, thesis obstacle, the payload of "
            "the controller's thesis test (310/315/250 N), no model mismatch.",
        )
    ]
    for task in TASKS[1:]:
        out.append(
            Scenario(
                name=f"thesis-{task}",
                task=task,
                obstacle_centre=centre,  # type: ignore[arg-type]
                payload=None,
                mismatch=0.0,
                group="nominal",
                description=f"The thesis conditions with the {task!r} task variant.",
            )
        )
    return out


def _eval_scenarios(seed: int, n_per_task: int, ranges: dict[str, Any]) -> list[Scenario]:
    rng = np.random.default_rng(seed)
    half = np.asarray(ranges["obstacle_offset_m"], dtype=np.float64)
    p_lo, p_hi = (float(v) for v in ranges["payload_N"])
    m_lo, m_hi = (float(v) for v in ranges["mismatch"])
    centre = np.asarray(params.OBSTACLE_CENTRE, dtype=np.float64)
    out = []
    k = 0
    for _ in range(n_per_task):
        for task in TASKS:
            k += 1
            offset = rng.uniform(-half, half)
            obstacle = tuple(round(float(v), 3) for v in centre + offset)
            payload = float(round(rng.uniform(p_lo, p_hi)))
            mismatch = round(float(rng.uniform(m_lo, m_hi)), 2)
            out.append(
                Scenario(
                    name=f"eval-{k:02d}",
                    task=task,
                    obstacle_centre=obstacle,  # type: ignore[arg-type]
                    payload=payload,
                    mismatch=mismatch,
                    group="eval",
                    description=f"{task} task, obstacle {list(obstacle)} m, payload "
                    f"{payload:.0f} N, mismatch +-{100 * mismatch:.0f}%",
                )
            )
    return out


def generate_document(
    seed: int = GENERATION_SEED, n_per_task: int = N_PER_TASK, ranges: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The scenario-file document (with its ``sha256``), drawn from ``seed``."""
    ranges = dict(RANGES if ranges is None else ranges)
    scenarios = _nominal_scenarios() + _eval_scenarios(seed, n_per_task, ranges)
    doc: dict[str, Any] = {
        "format": FORMAT,
        "description": "puma-gym leaderboard scenario set; see leaderboard/scenarios.py",
        "generator": {
            "seed": int(seed),
            "n_per_task": int(n_per_task),
            "tasks": list(TASKS),
            "ranges": ranges,
            "obstacle_nominal_m": [float(v) for v in params.OBSTACLE_CENTRE],
        },
        "scenarios": [s.to_dict() for s in scenarios],
    }
    doc["sha256"] = content_hash(doc)
    return doc


def dump_document(doc: dict[str, Any]) -> str:
    return json.dumps(doc, indent=2) + "\n"


@dataclass(frozen=True)
class ScenarioSet:
    """The loaded, verified scenario file."""

    scenarios: tuple[Scenario, ...]
    sha256: str
    path: str

    def names(self) -> list[str]:
        return [s.name for s in self.scenarios]

    def by_name(self, name: str) -> Scenario:
        for s in self.scenarios:
            if s.name == name:
                return s
        raise KeyError(name)


def load_scenarios(
    path: str | Path | None = None, expected_sha256: str | None = None
) -> ScenarioSet:
    """Load and verify a scenario file (default: the shipped ``leaderboard/scenarios.json``).

    Raises :class:`ScenarioFileError`, naming the file, if it is missing, not a regular file,
    larger than :data:`MAX_FILE_BYTES`, not UTF-8 JSON (nested at most
    ``puma_gym.userfiles.MAX_JSON_DEPTH`` deep) or malformed, if its
    content does not match its embedded hash, or (shipped file, or ``expected_sha256`` given)
    if its hash is not the expected one.
    """
    p = Path(path) if path is not None else SCENARIO_FILE
    if expected_sha256 is None and p.resolve() == SCENARIO_FILE.resolve():
        expected_sha256 = PINNED_SHA256
    doc = read_user_json(p, what="scenario file", max_bytes=MAX_FILE_BYTES, error=ScenarioFileError)
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or "scenarios" not in doc:
        raise ScenarioFileError(f"scenario file {p} is not a {FORMAT} document")
    actual = content_hash(doc)
    if doc.get("sha256") != actual:
        raise ScenarioFileError(
            f"scenario file {p}: its content hash {actual} does not match the hash it "
            f"records ({doc.get('sha256')}); the file was edited or damaged. Regenerate it "
            "with `python -m leaderboard.scenarios --write` or restore it from git."
        )
    if expected_sha256 is not None and actual != expected_sha256:
        raise ScenarioFileError(
            f"scenario file {p}: hash {actual} is not the expected {expected_sha256}; "
            "results would not be comparable with this version's leaderboard."
        )
    entries = doc["scenarios"]
    if not isinstance(entries, list) or not entries:
        raise ScenarioFileError(
            f"scenario file {p}: 'scenarios' must be a non-empty list of scenario objects, "
            f"got {type(entries).__name__} {entries!r:.60}"
        )
    scenarios_list = []
    for i, entry in enumerate(entries):
        try:
            scenarios_list.append(Scenario.from_dict(entry))
        except (TypeError, ValueError, AttributeError) as exc:
            raise ScenarioFileError(f"scenario file {p}: scenarios[{i}]: {exc}") from None
    scenarios = tuple(scenarios_list)
    names = [s.name for s in scenarios]
    if len(set(names)) != len(names):
        raise ScenarioFileError(f"scenario file {p}: duplicate scenario names")
    return ScenarioSet(scenarios=scenarios, sha256=actual, path=str(p))


def select_scenarios(scenario_set: ScenarioSet, spec: str | list[str]) -> list[Scenario]:
    """Scenarios named by ``spec``: ``all``, a group (``nominal``, ``eval``), names or
    shell patterns (``eval-*``), comma-separated or as a list. Order: the file's."""
    items = spec if isinstance(spec, list) else [spec]
    tokens = [t.strip() for item in items for t in str(item).split(",") if t.strip()]
    if not tokens:
        raise ValueError("no scenario selected")
    chosen: set[str] = set()
    names = scenario_set.names()
    for tok in tokens:
        if tok == "all":
            chosen.update(names)
        elif tok in GROUPS:
            chosen.update(s.name for s in scenario_set.scenarios if s.group == tok)
        else:
            hits = fnmatch.filter(names, tok)
            if not hits:
                import difflib

                close = difflib.get_close_matches(tok, names + ["all", *GROUPS], n=3)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                raise ValueError(
                    f"unknown scenario {tok!r}{hint} (known: all, {', '.join(GROUPS)}, "
                    f"{', '.join(names)})"
                )
            chosen.update(hits)
    return [s for s in scenario_set.scenarios if s.name in chosen]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m leaderboard.scenarios",
        description="Print, check or regenerate the leaderboard scenario set.",
    )
    ap.add_argument("--write", action="store_true", help=f"regenerate {SCENARIO_FILE}")
    ap.add_argument("--check", action="store_true", help="verify the file (the default)")
    args = ap.parse_args(argv)
    if args.write:
        doc = generate_document()
        SCENARIO_FILE.write_text(dump_document(doc))
        print(f"wrote {SCENARIO_FILE}")
        print(f'pin it in leaderboard/scenarios.py: PINNED_SHA256 = "{doc["sha256"]}"')
        return 0
    try:
        ss = load_scenarios()
    except ScenarioFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    print(f"{ss.path}: sha256 {ss.sha256}, {len(ss.scenarios)} scenarios")
    for s in ss.scenarios:
        print(f"  {s.name:24s} {s.group:8s} {s.description}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
