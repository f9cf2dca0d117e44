"""``pfbench replay FILE.rrd``: open a recorded planning run in the rerun viewer.

The file is checked first (exists, is a file, ends in ``.rrd``, starts with rerun's ``RRF2``
magic); then the ``rerun`` viewer executable of this environment is run on it
(``rerun FILE.rrd`` does the same by hand).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

from pfdata.errors import PFError

#: The first bytes of every rerun recording file.
RRD_MAGIC = b"RRF2"


def check_rrd_file(path: str | os.PathLike) -> Path:
    """``path`` resolved, if it is a readable rerun recording; one-line :class:`PFError` otherwise."""
    path = Path(path)
    if not path.exists():
        raise PFError(f"no such recording: {path}")
    if not path.is_file():
        raise PFError(f"{path} is not a file")
    if path.suffix != ".rrd":
        raise PFError(f"{path.name} is not an .rrd recording")
    try:
        with path.open("rb") as fh:
            head = fh.read(len(RRD_MAGIC))
    except OSError as exc:
        raise PFError(f"cannot read {path}: {exc}") from exc
    if head != RRD_MAGIC:
        raise PFError(f"{path.name} is not a rerun recording (bad header)")
    return path.resolve()


def rerun_executable() -> str:
    """The ``rerun`` CLI: beside this Python (the venv's ``bin``), else on ``PATH``."""
    local = Path(sys.executable).with_name("rerun")
    if local.is_file() and os.access(local, os.X_OK):
        return str(local)
    found = shutil.which("rerun")
    if found is None:
        raise PFError("the rerun viewer is not installed (pip install rerun-sdk)")
    return found


def viewer_command(path: str | os.PathLike) -> list[str]:
    """The command that opens ``path`` in the viewer (after checking the file)."""
    return [rerun_executable(), str(check_rrd_file(path))]


def main(args: Any) -> int:
    """Entry point of ``pfbench replay`` (``args.file``): run the viewer, return its exit code."""
    cmd = viewer_command(args.file)
    try:
        return int(subprocess.run(cmd, check=False).returncode)
    except OSError as exc:
        raise PFError(f"cannot start the rerun viewer: {exc}") from exc
