"""Write a complete generated/ tree atomically.

Everything is first written into a fresh sibling directory; only when all
files are there does it replace the target (two renames, with the old tree
restored if the second fails). A failed or interrupted run leaves the
target exactly as it was.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path


def file_sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def write_tree(target: Path, files: dict[str, bytes]) -> None:
    """Replace directory ``target`` by one holding exactly ``files``.

    Parameters
    ----------
    target : Path
        The output directory (created if missing).
    files : dict of str to bytes
        Relative path -> content.
    """
    target = Path(target).resolve()
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    for stale in parent.glob(f".{target.name}.new-*"):
        shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.new-", dir=parent))
    try:
        for rel, data in sorted(files.items()):
            p = tmp / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        os.chmod(tmp, 0o755)
        old = None
        if target.exists():
            old = parent / f".{target.name}.old-{os.getpid()}"
            if old.exists():
                shutil.rmtree(old)
            os.replace(target, old)
        try:
            os.replace(tmp, target)
        except BaseException:
            if old is not None:
                os.replace(old, target)
            raise
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
