"""``synthair kernels [--build]``: how this installation runs its hot kernels.

Without options it prints the choice this process makes (``compiled.py``: ahead of time,
numba's JIT, or plain Python) and whether the ahead-of-time module for the installed
sources is built. ``--build`` builds it (``kernels_build.py``; about a minute, once per
install or upgrade; it needs numba and a C compiler with Python's headers), in a child
process that runs numba's JIT. Exit 0, or 1 when a build was asked for and failed (the
service then runs the JIT, or plain Python where executable memory is denied).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys

from synthair_companion import compiled
from synthair_companion.kernels_build import built_module


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--build", action="store_true",
                   help="compile the kernels ahead of time for this machine (about a "
                   "minute; a no-op when the module of these sources is built)")
    p.add_argument("--force", action="store_true", help="with --build: build even if built")


def run(args: argparse.Namespace) -> int:
    built_now = False
    if args.build and (args.force or built_module() is None):
        env = {**os.environ, compiled.KERNELS_ENV: "jit"}
        print("compiling the kernels ahead of time (about a minute) ...", file=sys.stderr,
              flush=True)
        rc = subprocess.call([sys.executable, "-m", "synthair_companion.kernels_build"],
                             env=env)
        if rc:
            return 1
        built_now = True
    built = built_module()
    print(f"ahead-of-time module for these sources: "
          f"{built or 'not built (synthair kernels --build)'}")
    if built_now:
        print("kernels: compiled ahead of time from the next start on")
        return 0
    print(f"kernels: {compiled.DESCRIPTION} ({compiled.KERNELS})")
    if compiled.KERNELS != "aot" and built:
        print(f"  the module is not used: {compiled.KERNELS_ENV}="
              f"{os.environ.get(compiled.KERNELS_ENV, '')!r}, or it did not load")
    return 0
