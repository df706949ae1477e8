"""Where a command writes: one rule for every output folder and file, so that no command loses or mixes data.

An existing output is refused unless it is the same job resumed or the user asks to replace it:

- a fresh (missing or empty) folder is created and gets a job record, ``job.yaml``: the command that made
  it and the configuration that defines what it holds, with a hash of that configuration, the package
  version and (for a git checkout) the commit;
- ``resume``: the folder must hold a job record of the same command whose configuration equals this one
  (fields that do not change what is produced, such as worker counts, may differ); otherwise the error
  names the differing fields;
- ``overwrite``: the folder's old contents are removed first, so nothing old is left beside the new;
- anything else that exists is refused, and so is an output that is, contains or lies inside an input.

:func:`output_dir` also removes a folder it created when the command then fails on a mistake
(:class:`~agninav.errors.AgniNavError`), so a mistake leaves the file system as it was. An interrupted or
crashed job keeps its folder: that is what ``resume`` continues.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import asdict, is_dataclass
from pathlib import Path

import yaml

from agninav.atomic import atomic_write_bytes
from agninav.errors import AgniNavError

JOB_RECORD = "job.yaml"


class OutputError(AgniNavError):
    """An output path that cannot be used as asked (exists, is an input, is not writable, nothing to resume)."""


OUTPUT_CONTROLS = ("out", "resume", "overwrite")
"""Options that say where a job writes and how, not what it produces: never part of its job record."""


def job_options(options, drop: Iterable[str] = ()) -> dict:
    """The options of a job (a config dataclass or the parsed ``argparse.Namespace`` of a command) for its job
    record: all but :data:`OUTPUT_CONTROLS` and ``drop``."""
    fields = asdict(options) if is_dataclass(options) else vars(options)
    return {k: v for k, v in fields.items() if k not in (*OUTPUT_CONTROLS, *drop)}


def config_hash(config: Mapping) -> str:
    """SHA-256 of the configuration's canonical JSON (sorted keys): equal configurations, equal hashes."""
    return hashlib.sha256(json.dumps(_plain(config), sort_keys=True).encode()).hexdigest()


def _plain(value):
    """JSON-able copy: tuples as lists, paths as strings, nested mappings as dicts."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    return value


def _provenance() -> dict[str, str]:
    """The package version and, for a git checkout of it, the commit (with ``+dirty`` when it has changes)."""
    from agninav import __version__

    out = {"agninav_version": __version__}
    source = Path(__file__).resolve().parent
    try:
        commit = subprocess.run(
            ["git", "-C", str(source), "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5, check=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return out  # an installed package, or no git: the version says enough
    out["git_commit"] = commit + ("+dirty" if dirty else "")
    return out


def read_job(folder: str | os.PathLike) -> dict | None:
    """The job record of ``folder`` (``command``, ``config``, ``config_hash``), or None when there is none."""
    path = Path(folder) / JOB_RECORD
    if not path.is_file():
        return None
    try:
        record = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise OutputError(f"{path}: unreadable job record ({exc})") from None
    if not isinstance(record, dict) or not {"command", "config"} <= set(record):
        raise OutputError(f"{path}: not a job record (expected the keys command and config)")
    return record


def _check_not_an_input(out: Path, inputs: Iterable[str | os.PathLike], option: str, *, inside_ok: bool) -> None:
    target = out.resolve()
    for given in inputs:
        source = Path(given).resolve()
        inside = target.is_relative_to(source) and not inside_ok
        if target == source or source.is_relative_to(target) or inside:
            raise OutputError(f"{option} {out}: would replace or write into the input {given}; choose another {option}")


def _check_writable(path: Path, option: str) -> None:
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{option} {path}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {path}: {parent} is not writable")


def _differences(recorded: Mapping, now: Mapping, volatile: Iterable[str]) -> list[str]:
    recorded, now = _plain(recorded), _plain(now)
    keys = sorted((set(recorded) | set(now)) - set(volatile))
    return [f"{k} = {recorded.get(k)!r} there, {now.get(k)!r} now" for k in keys if recorded.get(k) != now.get(k)]


def claim_output_dir(
    out: str | os.PathLike,
    command: str,
    config: Mapping,
    *,
    resume: bool = False,
    overwrite: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    volatile: Iterable[str] = (),
    option: str = "--out",
    resumable: bool = True,
) -> bool:
    """Make ``out`` the output folder of ``command`` run with ``config`` (see the module rules).

    ``inputs`` are the paths the command reads; ``volatile`` the configuration fields a resumed run may change;
    ``resumable`` False for a command without ``--resume`` (its errors do not suggest it).
    Returns True when the job resumes an existing folder, False when it starts in an empty one.
    """
    out = Path(out)
    if resume and overwrite:
        raise OutputError("--resume and --overwrite exclude each other: continue the job, or replace it")
    _check_not_an_input(out, inputs, option, inside_ok=False)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {out}: is a file, not a folder")
    _check_writable(out, option)
    occupied = out.is_dir() and any(out.iterdir())
    if resume:
        record = read_job(out) if occupied else None
        if record is None:
            raise OutputError(f"--resume: nothing to resume in {out} (no {JOB_RECORD}); leave out --resume to start")
        if record["command"] != command:
            raise OutputError(f"--resume: {out} holds the output of `agninav {record['command']}`, not of {command}")
        diff = _differences(record["config"], config, volatile)
        if diff:
            raise OutputError(
                f"--resume: {out} was made with other options: {'; '.join(diff)}. Resume with the same options, "
                "or start afresh with --overwrite or another --out"
            )
        return True
    if occupied:
        if not overwrite:
            record = read_job(out)
            made_by = f"the output of `agninav {record['command']}`" if record else "files"
            same_job = record and record["command"] == command and resumable
            hint = "give --resume to continue it, " if same_job else ""
            raise OutputError(f"{option} {out}: exists and holds {made_by}; {hint}give --overwrite to replace it")
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    record = {"command": command, "config": _plain(config), "config_hash": config_hash(config), **_provenance()}
    atomic_write_bytes(out / JOB_RECORD, yaml.safe_dump(record, sort_keys=False).encode())
    return False


@contextmanager
def output_dir(out: str | os.PathLike, command: str, config: Mapping, **options) -> Iterator[bool]:
    """:func:`claim_output_dir` as a context: a folder created here is removed again when the body fails on a
    mistake (an :class:`AgniNavError`). Yields True when resuming."""
    out = Path(out)
    existed = out.exists()
    resuming = claim_output_dir(out, command, config, **options)
    try:
        yield resuming
    except AgniNavError:
        if not existed:
            shutil.rmtree(out, ignore_errors=True)
        raise


def check_output_path(
    path: str | os.PathLike,
    *,
    folder: bool = False,
    overwrite: bool = False,
    inputs: Iterable[str | os.PathLike] = (),
    option: str = "--out",
    inside_ok: bool | None = None,
) -> Path:
    """Check that the output ``path`` (a file, or with ``folder`` one folder written as a whole, such as a bag)
    may be written: not an input, of the right kind, writable, and absent unless ``overwrite``.

    A file may lie inside an input folder (labels beside their dataset) but never be one of the inputs, a
    folder only with ``inside_ok``; the caller writes atomically, so nothing is replaced until the new output
    is complete.
    """
    path = Path(path)
    _check_not_an_input(path, inputs, option, inside_ok=not folder if inside_ok is None else inside_ok)
    if folder and path.exists() and not path.is_dir():
        raise OutputError(f"{option} {path}: is a file, not a folder")
    if not folder and path.is_dir():
        raise OutputError(f"{option} {path}: is a folder, not a file")
    if path.exists() and not overwrite:
        raise OutputError(f"{option} {path}: exists; give --overwrite to replace it")
    _check_writable(path, option)
    return path
