"""Output folders and report files: where a command may write, and writing atomically.

Everything of a run is written into a fresh temporary sibling folder and
renamed onto ``DIR`` only when complete, so an interrupted or failed write
never leaves a half-written output folder.

An output folder is only ever replaced when formation-mj wrote it: every
folder it writes holds :data:`MARKER`, a small JSON file listing the files
it wrote. An existing ``DIR`` is replaced when it is empty, or when every
file in it is listed in its marker (a folder written before markers existed
is recognised by its file names, :data:`KNOWN_OUTPUTS`); anything else is
refused with a :class:`~formation_mj.errors.UsageError` naming the folder and
a file it would lose, before anything is simulated or written, unless the
user passes ``--overwrite``. Even then the folder may not contain the
current working folder or an input file of the command.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from formation_mj.errors import UsageError

#: The file in every output folder that says formation-mj wrote it, and what.
MARKER = ".formation-mj.json"
#: File names of the output folders formation-mj wrote before :data:`MARKER`
#: existed (run, compare and its per-plant subfolders): such a folder is
#: recognised as formation-mj's when it holds nothing else.
KNOWN_OUTPUTS: frozenset[str] = frozenset({
    "metrics.json", "timeseries.parquet", "run.rrd", "run.mcap", "trajectory.png",
    "states.png", "controls.png", "compare.md", "compare.json", "compare.png",
    "paper-report.md", "paper-report.json", "paper-report.png",
})
#: What a sweep folder holds besides its marker: the files it rewrites and the
#: part files it adds one by one (``parts/<run key>.json``, their temporary files).
SWEEP_OUTPUTS = re.compile(
    r"(sweep\.json|results\.parquet|summary\.md|pareto\.png|\.results\.parquet\.\d+\.tmp"
    r"|parts/|parts/[0-9a-f]{20}\.json|parts/\.[0-9a-f]{20}\.json\.\d+\.tmp)")
#: What a leaderboard folder holds besides its marker (it grows like a sweep's).
LEADERBOARD_OUTPUTS = re.compile(
    r"(leaderboard\.json|results\.parquet|leaderboard\.md|tradeoff\.png"
    r"|\.results\.parquet\.\d+\.tmp"
    r"|parts/|parts/[0-9a-f]{20}\.json|parts/\.[0-9a-f]{20}\.json\.\d+\.tmp)")
#: The folders that grow a part per finished run, and what each owns.
_GROWING = {"sweep": SWEEP_OUTPUTS, "leaderboard": LEADERBOARD_OUTPUTS}
#: How many unknown files an error message names.
_SHOWN = 3


def output_path(path: str | Path) -> Path:
    """The absolute output path with every symlink resolved.

    A symlink given as ``--out`` is followed: the folder it points to is
    what is written (and replaced), the link itself is left alone.
    """
    return Path(os.path.realpath(os.path.expanduser(os.fspath(path))))


def _walk(folder: Path) -> Iterator[str]:
    """Relative paths (POSIX) of every file, link and empty folder under ``folder``."""
    for root, dirs, files in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        for name in files:
            yield (rel / name).as_posix()
        for name in list(dirs):
            p = Path(root) / name
            if p.is_symlink():
                dirs.remove(name)
                yield (rel / name).as_posix()
            elif not any(p.iterdir()):
                yield (rel / name).as_posix() + "/"


def read_marker(folder: Path) -> dict[str, Any] | None:
    """The marker of an output folder, or None when it has none (or a broken one)."""
    try:
        doc = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if (not isinstance(doc, dict) or doc.get("tool") != "formation-mj"
            or not isinstance(doc.get("files"), list)):
        return None
    return doc


def foreign_files(folder: Path, kind: str = "run") -> list[str]:
    """Files in ``folder`` that formation-mj did not write (relative paths, sorted).

    Empty for an empty folder and for one whose every file its marker lists
    (or, without a marker, whose every file has a :data:`KNOWN_OUTPUTS` name,
    no deeper than one subfolder). A ``kind="sweep"`` folder, which grows a
    part file per finished run, owns what :data:`SWEEP_OUTPUTS` matches, and
    only a sweep folder (or an empty one) may hold a sweep; the same for
    ``kind="leaderboard"`` (:data:`LEADERBOARD_OUTPUTS`).
    """
    entries = sorted(_walk(folder))
    marker = read_marker(folder)
    if kind in _GROWING:
        if marker is not None and marker.get("kind") != kind:
            return entries
        owned = {MARKER} | (set(map(str, marker["files"])) if marker is not None else set())
        return [e for e in entries if e not in owned and not _GROWING[kind].fullmatch(e)]
    if marker is not None:
        owned = {str(f) for f in marker["files"]} | {MARKER}
        return [e for e in entries if e not in owned]
    return [e for e in entries
            if e.endswith("/") or e.count("/") > 1 or e.rsplit("/", 1)[-1] not in KNOWN_OUTPUTS]


def _writable_parent(target: Path, option: str) -> None:
    """The nearest existing ancestor of ``target`` is a folder we may create entries in."""
    parent = target.parent
    while not parent.exists():
        if parent.is_symlink():  # a dangling link on the way
            raise UsageError(f"{target}: {option}: {parent} is a broken symbolic link")
        parent = parent.parent
    if not parent.is_dir():
        raise UsageError(f"{target}: {option}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise UsageError(f"{target}: {option}: cannot write in {parent} (permission denied)")
    # Permissions do not tell everything (a read-only or pseudo file system, an
    # immutable folder, root's access): create and remove a file there.
    try:
        fd, probe = tempfile.mkstemp(prefix=".formation-mj-probe.", dir=parent)
    except OSError as exc:
        raise UsageError(f"{target}: {option}: cannot write in {parent} "
                         f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_dir(target: Path, overwrite: bool = False, option: str = "--out",
                     inputs: Iterable[str | Path] = (), kind: str = "run") -> Path:
    """Check, before anything runs, that ``target`` may be (re)placed by an output folder.

    Parameters
    ----------
    target : the output folder (resolved with :func:`output_path`).
    overwrite : replace a folder formation-mj did not write (``--overwrite``).
    option : the option that named it, for messages.
    inputs : files the command reads; the output folder may not contain them.
    kind : what will be written (``"run"``, ``"compare"``, ``"sweep"`` ...), see
        :func:`foreign_files`.

    Returns
    -------
    Path
        The resolved target.

    Raises
    ------
    UsageError
        The target is a file, contains the working folder or an input, cannot
        be created, or holds files formation-mj did not write (without
        ``overwrite``).
    """
    target = output_path(target)
    if target == Path(target.anchor):
        raise UsageError(f"{target}: {option}: cannot use a filesystem root as output folder")
    if len(target.name.encode()) > 200:
        raise UsageError(f"{target.name[:40]}...: {option}: folder name too long "
                         f"({len(target.name.encode())} bytes; at most 200)")
    _writable_parent(target, option)
    if not target.exists():
        return target
    if not target.is_dir():
        raise UsageError(f"{target}: {option}: exists and is not a folder")
    cwd = output_path(Path.cwd())
    if cwd == target or target in cwd.parents:
        raise UsageError(f"{target}: {option}: is the current folder or contains it; "
                         f"formation-mj replaces its output folder as a whole, so give a "
                         f"folder of its own (e.g. {option} ./run)")
    for f in inputs:
        p = output_path(f)
        if target in p.parents:
            raise UsageError(f"{target}: {option}: contains the input file {p}; give a "
                             f"folder of its own")
    if not os.access(target, os.W_OK | os.X_OK):
        raise UsageError(f"{target}: {option}: cannot write in this folder (permission denied)")
    if overwrite:
        return target
    foreign = foreign_files(target, kind)
    if foreign:
        shown = ", ".join(repr(f) for f in foreign[:_SHOWN])
        more = f" and {len(foreign) - _SHOWN} more" if len(foreign) > _SHOWN else ""
        raise UsageError(f"{target}: {option}: the folder exists and holds files formation-mj "
                         f"did not write ({shown}{more}); nothing was written. Choose another "
                         f"{option}, or pass --overwrite to replace the folder")
    return target


def write_marker(folder: Path, kind: str) -> None:
    """Write :data:`MARKER` into ``folder``, listing every file in it (``kind``: run ...)."""
    files = sorted(e for e in _walk(folder) if e != MARKER)
    doc = {"tool": "formation-mj", "kind": kind, "files": files}
    (folder / MARKER).write_text(json.dumps(doc, indent=1) + "\n", encoding="utf-8")


def fsync_dir(folder: Path) -> None:
    """Make a rename in ``folder`` durable (where the platform allows it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file, fsync and rename."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


def check_output_file(path: str | Path, overwrite: bool, option: str,
                      ours: Callable[[bytes], bool]) -> Path:
    """Check, before anything runs, that a report file may be written at ``path``.

    Parameters
    ----------
    path : the file (``--junit FILE``, ``--json FILE``).
    overwrite : replace a file formation-mj did not write.
    option : the option that named it, for messages.
    ours : tells from the first 4 kB of an existing file whether formation-mj
        wrote it (then it may be replaced).

    Raises
    ------
    UsageError
        The path is a folder, cannot be created, or is a file formation-mj
        did not write (without ``overwrite``).
    """
    target = output_path(path)
    if len(target.name.encode()) > 250:
        raise UsageError(f"{target.name[:40]}...: {option}: file name too long")
    if target.is_dir():
        raise UsageError(f"{target}: {option}: is a folder, expected a file name")
    _writable_parent(target, option)
    if target.exists():
        if not target.is_file():
            raise UsageError(f"{target}: {option}: exists and is not a regular file")
        if not os.access(target, os.W_OK):
            raise UsageError(f"{target}: {option}: cannot write this file (permission denied)")
        if not overwrite:
            try:
                with open(target, "rb") as fh:
                    head = fh.read(4096)
            except OSError as exc:
                raise UsageError(f"{target}: {option}: cannot read it: {exc.strerror}") from None
            if not ours(head):
                raise UsageError(f"{target}: {option}: the file exists and formation-mj did "
                                 f"not write it; nothing was written. Choose another file, or "
                                 f"pass --overwrite to replace it")
    elif target.parent.exists() and not os.access(target.parent, os.W_OK | os.X_OK):
        raise UsageError(f"{target}: {option}: cannot write in {target.parent} "
                         f"(permission denied)")
    return target


class OutputKept(Exception):
    """The outputs are complete but could not replace the target; ``folder`` holds them."""

    def __init__(self, message: str, folder: Path) -> None:
        super().__init__(message)
        self.folder = folder


@contextmanager
def atomic_directory(target: Path, kind: str = "run", overwrite: bool = False,
                     inputs: Iterable[str | Path] = ()) -> Iterator[Path]:
    """Yield a temporary folder that replaces ``target`` when the block succeeds.

    ``target`` is checked with :func:`check_output_dir` (callers check it
    once more before their work starts, so a bad path costs nothing). On
    success the marker is written, a previous ``target`` is moved aside, the
    temporary folder renamed onto ``target`` and the old one deleted. If the
    target changed during the work so that it now holds files formation-mj
    did not write, it is left alone and :class:`OutputKept` names the
    folder that holds the new outputs.
    """
    inputs = tuple(inputs)
    target = check_output_dir(target, overwrite, inputs=inputs)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    # mkdtemp makes the folder private (0700); give it the usual mode.
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)
    try:
        yield tmp
        write_marker(tmp, kind)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        check_output_dir(target, overwrite, inputs=inputs)
    except UsageError as exc:
        kept = target.with_name(f"{target.name}.new-{os.getpid()}")
        tmp.rename(kept)
        raise OutputKept(f"{exc}; the outputs are in {kept}", kept) from None
    old = None
    if target.exists():
        old = target.with_name(f".{target.name}.old-{os.getpid()}")
        target.rename(old)
    tmp.rename(target)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
