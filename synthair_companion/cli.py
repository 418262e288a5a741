"""``synthair`` command line. Each command lives in ``synthair_companion.commands.<name>``
and exposes ``add_arguments(parser)`` and ``run(args) -> int``; it is imported only
when invoked, so ``synthair --help`` is instant.

Exit codes (design.md): 0 success, 2 bad usage or invalid config/input (one-line
reason naming the field or file), 1 other failure. An output a command cannot write,
or an input with nothing it can use, is bad usage: :func:`check_output`,
:func:`output_file` and :func:`unusable_log` are the commands' one way to say so.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO

from synthair_companion import __version__

#: name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "process": ("process", "offline: run the pipeline over a tlog as fast as possible"),
    "sim": ("sim", "built-in simulator: write a tlog (+ truth CSV) or stream live"),
    "replay": ("replay", "replay a tlog over UDP/TCP with the original timing"),
    "inject": ("inject", "rewrite a recorded tlog with injected sensor faults"),
    "thresholds": ("thresholds", "calibrate detector thresholds from healthy flights"),
    "run": ("run", "the daemon: MAVLink in/out, estimator, monitors"),
    "schema": ("schema", "print the JSON Schema of each Zenoh payload"),
    "evaluate": ("evaluate", "metrics and plots for one flight (against truth or the pitot)"),
    "check-config": ("check_config", "validate a config and print the effective settings"),
    "fit": ("fit", "identify force-model coefficients from a flight with a healthy pitot"),
    "kernels": ("kernels", "how the hot kernels run here; --build compiles them ahead of time"),
    "demo": ("demo", "the whole product on a simulated flight: simulator + daemon + Zenoh, "
             "with an injected pitot fault"),
}


class UsageError(Exception):
    """Bad usage or invalid config/input: exit code 2 with a one-line reason."""


#: An OSError on a named path with one of these is a path the command cannot use (bad
#: usage, exit 2); any other (disk full, I/O error) is the system failing (exit 1).
PATH_ERRNOS = frozenset({errno.ENOENT, errno.EACCES, errno.EPERM, errno.EISDIR,
                         errno.ENOTDIR, errno.EROFS, errno.ENAMETOOLONG, errno.ELOOP})


def check_output(path: Path, option: str, inputs: Sequence[Path] = ()) -> None:
    """Fail fast, before any long work, unless this process can write the file ``path``
    given as ``option``: not a directory, not one of ``inputs`` (the command's input
    files and other outputs), in a directory that exists (it is not created) and where
    a file can be created (one is, and removed at once) or, if the file exists, that it
    can be opened for writing (it is not truncated). UsageError naming the option, the
    path and the reason."""
    where = f"{option} {path}"
    if path.is_dir():
        raise UsageError(f"{where}: is a directory")
    for other in inputs:
        if path.resolve() == other.resolve() or (
                path.exists() and other.exists() and os.path.samefile(path, other)):
            raise UsageError(f"{option} must differ from {other}")
    parent = path.parent
    if not parent.is_dir():
        why = "is not a directory" if parent.exists() else "does not exist"
        raise UsageError(f"{where}: directory {parent} {why}")
    try:
        if not path.exists():
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            os.unlink(path)
        elif path.is_file():
            os.close(os.open(path, os.O_WRONLY | os.O_APPEND))
        elif not os.access(path, os.W_OK):  # a device or a pipe: opening one may block
            raise PermissionError(errno.EACCES, os.strerror(errno.EACCES))
    except OSError as exc:
        why = (f"cannot create a file in {parent}" if exc.errno == errno.ENOENT
               else f"cannot write: {exc.strerror or exc}")
        raise UsageError(f"{where}: {why}") from None


def check_output_dir(path: Path, option: str) -> None:
    """:func:`check_output` for a directory of outputs: an existing one files can be
    created in, or one that can be created in an existing directory (it is, and removed
    at once: the command creates it when it writes)."""
    where = f"{option} {path}"
    if path.exists() and not path.is_dir():
        raise UsageError(f"{where}: is not a directory")
    if not path.exists() and not path.parent.is_dir():
        raise UsageError(f"{where}: directory {path.parent} does not exist")
    try:
        if path.is_dir():
            probe = path / f".synthair-probe-{os.getpid()}"
            os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            os.unlink(probe)
        else:
            path.mkdir()
            path.rmdir()
    except OSError as exc:
        why = (f"cannot create files in {path if path.is_dir() else path.parent}"
               if exc.errno == errno.ENOENT else f"cannot write: {exc.strerror or exc}")
        raise UsageError(f"{where}: {why}") from None


@contextmanager
def output_file(path: Path, option: str, mode: str = "w",
                inputs: Sequence[Path] = ()) -> Iterator[IO]:
    """``path`` (:func:`check_output` first) written whole or not at all: the block
    writes a hidden temporary file beside it, renamed over ``path`` when the block ends
    and removed when it raises, so a command that fails (a UsageError on its input, say)
    leaves no partial or empty output and an earlier file of that name as it was. A
    path that exists and is not a regular file (a device, a pipe) is written directly."""
    check_output(path, option, inputs)
    if path.exists() and not path.is_file():
        with open(path, mode) as fh:
            yield fh
        return
    path = path.resolve() if path.is_symlink() else path  # the file it names is replaced
    tmp = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        fh = os.fdopen(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666), mode)
    except OSError as exc:
        raise UsageError(f"{option} {path}: cannot write: {exc.strerror or exc}") from None
    try:
        with fh:
            yield fh
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def unusable_log(path: Path, records: int, window: bool = False) -> UsageError:
    """The error for a log that gave a command no filter step: ``records`` MAVLink
    records read (0: not a telemetry log at all); ``window``: --start/--end were given."""
    if not records:
        return UsageError(f"{path}: no MAVLink frames (not a telemetry log, or empty)")
    where = " between --start and --end" if window else ""
    return UsageError(f"{path}: no filter step in its {records} MAVLink records{where} "
                      "(the vehicle never took off, or no IMU, attitude or velocity "
                      "messages)")


def _available() -> dict[str, tuple[str, str]]:
    out = {}
    for name, (mod, help_) in COMMANDS.items():
        if importlib.util.find_spec(f"synthair_companion.commands.{mod}") is not None:
            out[name] = (mod, help_)
    return out


def build_parser(load: str | None = None) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="synthair",
        description="Synthetic air data (airspeed and wind without the pitot) and pitot/"
        "sensor fault monitoring beside a drone autopilot.",
    )
    parser.add_argument("--version", action="version", version=f"synthair {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (mod, help_) in _available().items():
        p = sub.add_parser(name, help=help_, description=help_)
        if name == load:
            module = importlib.import_module(f"synthair_companion.commands.{mod}")
            module.add_arguments(p)
            p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    name = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser(load=name if name in COMMANDS else None)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2 if name is not None else 0
    try:
        return int(args._run(args) or 0)
    except UsageError as exc:
        print(f"synthair {name}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        sys.stderr.close()
        return 0
    except OSError as exc:
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"synthair {name}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2 if exc.filename and exc.errno in PATH_ERRNOS else 1
