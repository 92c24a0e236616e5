"""The agents' training pools (issue 14 item 3): reading a pool file.

A pool file (format :data:`POOL_FORMAT`, ``agents/pools/train_pool_v*.json``) holds
``entries`` (name, tier, ``options``: the env's reset options ``obstacle_centre``,
``obstacle_radius``, for ``mismatch`` ``payload`` and ``mismatch``, for ``moving_obstacle``
only ``obstacle_path``), the generator, the report and its own SHA-256 (canonical JSON
without the ``sha256`` key, as the scenario sets). :func:`load_pool` returns the options, the
sequence the env's ``scenario_pool`` draws from uniformly per episode; a pool with moving
entries needs an env with ``moving_obstacle=True`` (its static entries are then paths at
rest, the same episodes as without the flag).

The pools are drawn by :mod:`leaderboard.train_pool` (``python -m leaderboard.train_pool
--out FILE``: the evaluation tiers' own procedure with another seed; it lives in the
leaderboard package because it imports the tiers' generator, and ``agents`` imports nothing
from ``leaderboard``).
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from puma_gym.userfiles import read_user_json

__all__ = [
    "POOL_FORMAT",
    "POOL_DIR",
    "DEFAULT_POOL",
    "MAX_POOL_BYTES",
    "PoolFileError",
    "canonical_hash",
    "read_pool_file",
    "load_pool",
    "pool_sha256",
    "pool_has_moving",
]

POOL_FORMAT = "puma-gym-train-pool/1"
POOL_DIR = Path(__file__).resolve().parent / "pools"
DEFAULT_POOL = POOL_DIR / "train_pool_v2.json"
MAX_POOL_BYTES = 1 << 20
class PoolFileError(ValueError):
    """A pool file that is missing, too large, malformed, or whose hash does not match."""


def canonical_hash(doc: dict[str, Any]) -> str:
    """SHA-256 of the canonical JSON of ``doc`` without its ``sha256`` key."""
    body = {k: v for k, v in doc.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def read_pool_file(path: Path) -> dict[str, Any]:
    """The verified document of a pool file: a regular file of at most
    :data:`MAX_POOL_BYTES`, JSON of bounded depth (``puma_gym.userfiles``), its format and
    hash checked; every failure is a :class:`PoolFileError` naming the file."""
    doc = read_user_json(path, what="scenario pool", max_bytes=MAX_POOL_BYTES, error=PoolFileError)
    if not isinstance(doc, dict) or doc.get("format") != POOL_FORMAT:
        raise PoolFileError(f"scenario pool {path}: format must be {POOL_FORMAT!r}")
    if doc.get("sha256") != canonical_hash(doc):
        raise PoolFileError(f"scenario pool {path}: sha256 does not match its content")
    entries = doc.get("entries")
    if not isinstance(entries, list) or not entries:
        raise PoolFileError(f"scenario pool {path}: entries must be a non-empty list")
    for i, e in enumerate(entries):
        if not isinstance(e, dict) or not isinstance(e.get("options"), dict):
            raise PoolFileError(f"scenario pool {path}: entries[{i}] needs an 'options' mapping")
    return doc


def pool_sha256(path: str | Path = DEFAULT_POOL) -> str:
    """The embedded (and verified) SHA-256 of a pool file."""
    return str(read_pool_file(Path(path))["sha256"])


def load_pool(path: str | Path = DEFAULT_POOL, expect_sha256: str | None = None) -> list[dict[str, Any]]:
    """The reset-option mappings of a pool file (verified hash; ``expect_sha256``: also
    refuse a file whose hash is not this one)."""
    doc = read_pool_file(Path(path))
    if expect_sha256 is not None and doc["sha256"] != expect_sha256:
        raise PoolFileError(
            f"scenario pool {path}: sha256 {doc['sha256'][:12]}... is not the expected "
            f"{expect_sha256[:12]}..."
        )
    return [dict(e["options"]) for e in doc["entries"]]


def pool_has_moving(pool: Any) -> bool:
    """Whether a pool (the options of :func:`load_pool`) has a moving entry (then the env
    needs ``moving_obstacle=True``)."""
    return any("obstacle_path" in dict(e) for e in pool)
