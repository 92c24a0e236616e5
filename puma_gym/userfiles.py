"""One rule for every file the project reads from a user.

Model zips and their members, ``config.json``, scenario files and trajectory files are all
read through this module, so each of them is:

1. a **regular file**: a FIFO (reading it would block), a device (``/dev/zero`` never
   ends), a socket or a folder is refused, checked with ``os.stat`` *before* the file is
   opened and again with ``os.fstat`` on the opened descriptor (opened with
   ``O_NONBLOCK``, so even a FIFO swapped in between cannot block the open); with
   ``within=folder`` (a file the project finds inside a folder it was given, such as a
   checkpoint's ``config.json``), a symlink whose target lies outside that folder is
   refused too;
2. **size-capped before it is read**: the size ``fstat`` reports is compared with the cap
   first, then at most ``max_bytes + 1`` bytes are read (a file that grows while it is
   read is still refused), so a sparse 4 GB file costs nothing;
3. **parsed with bounded nesting** (JSON): the bracket depth outside strings is measured
   with a linear scan before ``json.loads`` runs, so a document nested 200,000 deep is
   refused instead of raising ``RecursionError``;
4. for a zip archive: the end-of-central-directory record is read first and an archive
   with more than ``max_entries`` members or an oversized central directory is refused
   before :class:`zipfile.ZipFile` parses it; a member is **decompressed as a stream and
   refused as soon as it passes its cap** (the size its header declares is not trusted),
   so a 1.5 MB archive whose member inflates to 1 GB costs one chunk of memory;
5. every failure (``OSError``, ``UnicodeDecodeError``, ``json.JSONDecodeError``,
   ``zipfile.BadZipFile``, ``zlib.error``, ``RuntimeError`` for an encrypted member,
   ``NotImplementedError`` for an unknown compression method, ...) becomes the caller's
   error type (``error=``, a ``ValueError`` subclass by default) with a message that
   names the file (and member) and what is allowed.

This module is part of the core package: it imports nothing from ``baselines``,
``agents`` or ``leaderboard``.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import stat
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

__all__ = [
    "UserFileError",
    "ErrorFactory",
    "MAX_JSON_DEPTH",
    "MAX_ZIP_ENTRIES",
    "MAX_ZIP_DIRECTORY_BYTES",
    "open_user_file",
    "read_user_bytes",
    "read_user_text",
    "read_user_json",
    "parse_json",
    "json_depth",
    "open_user_zip",
    "read_zip_member",
]

MAX_JSON_DEPTH = 64
"""Deepest JSON nesting (objects and arrays) read from a user file; the project's own
files nest at most 5 deep."""
MAX_ZIP_ENTRIES = 256
"""Most members a user zip may have (a Stable-Baselines3 model has 6 to 9)."""
MAX_ZIP_DIRECTORY_BYTES = 1024 * 1024
"""Largest central directory (bytes) of a user zip, checked before zipfile parses it."""
_CHUNK = 1024 * 1024
"""Read and inflate in 1 MiB chunks: the peak memory of a refused file is one chunk."""


class UserFileError(ValueError):
    """A user file that is missing, not a regular file, too large, or malformed."""


ErrorFactory = Callable[[str], Exception]
"""What a reader raises: a callable taking the message (an exception class)."""


def _kind(mode: int) -> str:
    if stat.S_ISDIR(mode):
        return "a directory"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISCHR(mode):
        return "a character device"
    if stat.S_ISBLK(mode):
        return "a block device"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.relative_to(folder)
    except ValueError:
        return False
    return True


def open_user_file(
    path: str | Path,
    *,
    what: str,
    max_bytes: int,
    within: str | Path | None = None,
    error: ErrorFactory = UserFileError,
) -> tuple[BinaryIO, int]:
    """Open the user file ``path`` for binary reading after the checks of the module
    docstring (regular file, at most ``max_bytes`` bytes, inside ``within`` if given).

    Returns the open file (the caller closes it) and its size in bytes. ``what`` names the
    file in messages (``"trajectory file"``, ``"checkpoint config"``).
    """
    p = Path(path)
    shown = str(p)
    real = Path(os.path.realpath(p))
    if within is not None:
        folder = Path(os.path.realpath(within))
        if not _inside(real, folder):
            raise error(
                f"{what} {shown} resolves to {real}, outside its folder {within} (a "
                "symlink?): only regular files inside the folder are read"
            )
    try:
        st = os.stat(real)
    except FileNotFoundError:
        raise error(f"cannot read {what} {shown}: not found (No such file or directory)") from None
    except OSError as exc:
        raise error(f"cannot read {what} {shown}: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise error(
            f"{what} {shown} is {_kind(st.st_mode)}, not a regular file: only regular files "
            "are read"
        )
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)
    flags |= getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(real, flags)
    except OSError as exc:
        raise error(f"cannot read {what} {shown}: {exc.strerror or exc}") from None
    try:
        fst = os.fstat(fd)
        if not stat.S_ISREG(fst.st_mode) or (fst.st_dev, fst.st_ino) != (st.st_dev, st.st_ino):
            raise error(f"{what} {shown} changed while it was opened: not read")
        if fst.st_size > max_bytes:
            raise error(
                f"{what} {shown} is {fst.st_size} bytes, above the {max_bytes} byte limit "
                f"for a {what}"
            )
        fh = os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise
    return fh, int(fst.st_size)


def _read_capped(fh: BinaryIO, max_bytes: int) -> bytes | None:
    """At most ``max_bytes`` bytes of ``fh``, or ``None`` if it holds more; read in
    chunks, so a size that lies costs at most one chunk more than the cap."""
    parts: list[bytes] = []
    total = 0
    while True:
        chunk = fh.read(min(_CHUNK, max_bytes + 1 - total))
        if not chunk:
            return b"".join(parts)
        parts.append(chunk)
        total += len(chunk)
        if total > max_bytes:
            return None


def read_user_bytes(
    path: str | Path,
    *,
    what: str,
    max_bytes: int,
    within: str | Path | None = None,
    error: ErrorFactory = UserFileError,
) -> bytes:
    """The bytes of the user file ``path`` (the checks of :func:`open_user_file`)."""
    fh, _ = open_user_file(path, what=what, max_bytes=max_bytes, within=within, error=error)
    with fh:
        try:
            data = _read_capped(fh, max_bytes)
        except OSError as exc:
            raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    if data is None:
        raise error(f"{what} {path} grew past the {max_bytes} byte limit while it was read")
    return data


def _decode(data: bytes, *, what: str, source: str, error: ErrorFactory) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(
            f"{what} {source} is not JSON (not UTF-8 text): byte {exc.start}: {exc.reason}"
        ) from None


def read_user_text(
    path: str | Path,
    *,
    what: str,
    max_bytes: int,
    within: str | Path | None = None,
    error: ErrorFactory = UserFileError,
) -> str:
    """The UTF-8 text of the user file ``path`` (the checks of :func:`open_user_file`)."""
    data = read_user_bytes(path, what=what, max_bytes=max_bytes, within=within, error=error)
    return _decode(data, what=what, source=str(path), error=error)


# A JSON string, closed or running to the end of the text (an unclosed string is invalid
# JSON anyway). The unrolled loop has no overlapping alternatives, so matching is linear.
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"?', re.S)
_OPEN = np.zeros(256, dtype=np.int8)
_OPEN[[ord("["), ord("{")]] = 1
_OPEN[[ord("]"), ord("}")]] = -1


def json_depth(text: str) -> int:
    """The deepest bracket nesting of ``text`` outside JSON strings (0 for a scalar), in
    linear time and without recursion (strings removed, then a chunked running sum)."""
    stripped = _JSON_STRING.sub("", text).encode("utf-8", "replace")
    raw = np.frombuffer(stripped, dtype=np.uint8)
    depth, deepest = 0, 0
    for start in range(0, raw.size, _CHUNK):
        steps = _OPEN[raw[start : start + _CHUNK]].astype(np.int64)
        running = depth + np.cumsum(steps)
        if running.size:
            deepest = max(deepest, int(running.max()))
            depth = int(running[-1])
    return deepest


def parse_json(
    text: str | bytes,
    *,
    what: str,
    source: str,
    max_depth: int = MAX_JSON_DEPTH,
    error: ErrorFactory = UserFileError,
) -> Any:
    """``json.loads(text)`` with nesting at most ``max_depth``; ``source`` names the file
    (and member) in the message of any failure."""
    if isinstance(text, bytes):
        text = _decode(text, what=what, source=source, error=error)
    depth = json_depth(text)
    if depth > max_depth:
        raise error(
            f"{what} {source} is nested {depth} deep, above the limit of {max_depth} "
            "(JSON objects and arrays)"
        )
    try:
        return json.loads(text)
    except RecursionError:  # pragma: no cover - max_depth is far below the recursion limit
        raise error(f"{what} {source} is nested too deep to parse") from None
    except ValueError as exc:  # JSONDecodeError, and int literals past sys.int_max_str_digits
        raise error(f"{what} {source} is not valid JSON: {exc}") from None


def read_user_json(
    path: str | Path,
    *,
    what: str,
    max_bytes: int,
    within: str | Path | None = None,
    max_depth: int = MAX_JSON_DEPTH,
    error: ErrorFactory = UserFileError,
) -> Any:
    """The JSON document in the user file ``path``: :func:`read_user_bytes`, then
    :func:`parse_json` (UTF-8, nesting at most ``max_depth``)."""
    data = read_user_bytes(path, what=what, max_bytes=max_bytes, within=within, error=error)
    return parse_json(data, what=what, source=str(path), max_depth=max_depth, error=error)


# ----------------------------------------------------------------------------- zip files
def _check_directory(
    fh: BinaryIO, *, what: str, source: str, size: int, max_entries: int, error: ErrorFactory
) -> None:
    """Refuse an archive whose central directory is too large before zipfile reads it
    whole (it allocates the size the end record declares, and one object per entry)."""
    try:
        end = zipfile._EndRecData(fh)  # type: ignore[attr-defined]  # noqa: SLF001
    except (OSError, ValueError, EOFError) as exc:
        raise error(f"{what} {source} is not a zip file: {exc}") from None
    if end is None:
        raise error(f"{what} {source} is not a zip file (no end-of-archive record)")
    entries = int(end[zipfile._ECD_ENTRIES_TOTAL])  # type: ignore[attr-defined]  # noqa: SLF001
    dir_size = int(end[zipfile._ECD_SIZE])  # type: ignore[attr-defined]  # noqa: SLF001
    if entries > max_entries:
        raise error(f"{what} {source} has {entries} members, above the limit of {max_entries}")
    if dir_size > min(size, MAX_ZIP_DIRECTORY_BYTES):
        raise error(
            f"{what} {source}: its central directory claims {dir_size} bytes (the file has "
            f"{size}; limit {MAX_ZIP_DIRECTORY_BYTES}): not a readable zip file"
        )
    fh.seek(0)


@contextlib.contextmanager
def open_user_zip(
    path: str | Path,
    *,
    what: str,
    max_bytes: int,
    within: str | Path | None = None,
    max_entries: int = MAX_ZIP_ENTRIES,
    error: ErrorFactory = UserFileError,
) -> Iterator[zipfile.ZipFile]:
    """The user zip archive ``path`` as an open :class:`zipfile.ZipFile` (closed on exit):
    the checks of :func:`open_user_file` (``max_bytes`` bounds the archive on disk), then
    at most ``max_entries`` members and a bounded central directory. Read members with
    :func:`read_zip_member`."""
    fh, size = open_user_file(path, what=what, max_bytes=max_bytes, within=within, error=error)
    with fh:
        _check_directory(
            fh, what=what, source=str(path), size=size, max_entries=max_entries, error=error
        )
        try:
            zf = zipfile.ZipFile(fh)
        except MemoryError:  # pragma: no cover - never disguise this one
            raise
        except Exception as exc:  # noqa: BLE001 - any failure parsing a user archive: refuse
            raise error(f"{what} {path} is not a zip file: {exc}") from None
        with zf:
            yield zf


def read_zip_member(
    zf: zipfile.ZipFile,
    name: str,
    *,
    what: str,
    source: str,
    max_bytes: int,
    error: ErrorFactory = UserFileError,
) -> bytes:
    """The member ``name`` of ``zf``, decompressed as a stream and refused as soon as more
    than ``max_bytes`` come out (the size in its header is not trusted); ``source`` names
    the archive in messages. A missing member, a bad CRC, corrupt compressed data, an
    encrypted member or an unsupported compression method is ``error`` naming the member.
    """
    label = f"{what} {source}: member {name!r}"
    try:
        info = zf.getinfo(name)
    except KeyError:
        raise error(f"{what} {source} has no {name!r} member") from None
    if info.file_size > max_bytes:
        raise error(
            f"{label} is {info.file_size} bytes uncompressed, above the {max_bytes} byte limit"
        )

    try:
        with zf.open(info) as member:
            data = _read_capped(member, max_bytes)  # type: ignore[arg-type]
    except MemoryError:  # pragma: no cover - never disguise this one
        raise
    except NotImplementedError as exc:  # an unknown compression method (e.g. 99, AES)
        raise error(
            f"{label} cannot be read: {exc} (allowed: stored, deflate, bzip2, lzma)"
        ) from None
    except RuntimeError as exc:  # zipfile: "File ... is encrypted, password required"
        raise error(f"{label} cannot be read: {exc} (encrypted members are not read)") from None
    except Exception as exc:  # noqa: BLE001 - BadZipFile (bad CRC), zlib.error, EOFError, ...
        raise error(f"{label} is corrupt: {type(exc).__name__}: {exc}") from None
    if data is None:
        raise error(
            f"{label} inflates past the {max_bytes} byte limit (its header says "
            f"{info.file_size} bytes): refused"
        )
    return data
