"""Keep numba's on-disk cache in step with every source the kernels read.

numba (``cache=True``) invalidates a cached function when *its own* file changes, not when a
function it calls from another file changes, nor when a module-level value it froze into
the machine code does (the Annex 4 table of :mod:`puma_gym.robot.dynamics`, the layout
sizes such as ``_ctrl.MP_SIZE``, the link lengths of :mod:`puma_gym.robot.params`): an edit
there would leave kernels that silently compute with the old numbers. So the cache folder
is stamped with a SHA-256 of all those sources; when the stamp does not match, the
package's cached kernels are removed before any is loaded, and numba compiles them again
(about 25 s of CPU). Called once, at the import of :mod:`puma_gym.fast`.

Only numba's default cache location (``__pycache__`` beside the sources) is managed; with
``NUMBA_CACHE_DIR`` set the user owns the cache and nothing is touched.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]  # puma_gym/

STAMP_NAME = "numba-sources.sha256"
"""The stamp file in the cache folder: the digest of :func:`kernel_sources`."""


def kernel_sources() -> list[Path]:
    """The files whose content the compiled kernels depend on: the kernels themselves and
    the modules whose module-level values they freeze (robot/*, task/obstacle.py)."""
    files = sorted((_PACKAGE / "fast").glob("*.py")) + sorted((_PACKAGE / "robot").glob("*.py"))
    return files + [_PACKAGE / "task" / "obstacle.py"]


def sources_digest(files: Iterable[Path]) -> str:
    """SHA-256 (hex) of the files' names and bytes, in the given order."""
    h = hashlib.sha256()
    for f in files:
        h.update(f.name.encode() + b"\0")
        h.update(f.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def refresh_stale_cache(
    cache_dir: Path | None = None, files: Iterable[Path] | None = None
) -> bool:
    """Remove the cached kernels (``*.nbi``, ``*.nbc``) of ``cache_dir`` (default: this
    package's ``__pycache__``) if its stamp does not match the digest of ``files`` (default:
    :func:`kernel_sources`), then write the stamp. True if the cache was cleared. File-system
    errors are not fatal: a folder numba cannot write to holds no cache to go stale."""
    if cache_dir is None:
        if os.environ.get("NUMBA_CACHE_DIR"):
            return False
        cache_dir = Path(__file__).resolve().parent / "__pycache__"
    digest = sources_digest(kernel_sources() if files is None else files)
    stamp = cache_dir / STAMP_NAME
    try:
        if stamp.read_text(encoding="ascii").strip() == digest:
            return False
    except (OSError, UnicodeDecodeError):
        pass
    try:
        for f in list(cache_dir.glob("*.nbi")) + list(cache_dir.glob("*.nbc")):
            f.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = cache_dir / f".{STAMP_NAME}.{os.getpid()}.tmp"
        tmp.write_text(digest + "\n", encoding="ascii")
        os.replace(tmp, stamp)
    except OSError:
        return False
    return True
