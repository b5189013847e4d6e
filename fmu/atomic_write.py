"""A file written whole or not at all: under a hidden temporary name beside it, then renamed
onto it, so a reader (another worker, a resumed campaign, what a crash leaves) finds the old
file or the new one, never half of one.

The temporary name is ``.NAME.tmpPID``: a killed writer's leftover is recognisable (the
campaign store sweeps such files aside when it opens a folder). Standard library only, as
build.py, which uses it, is loaded by setup.py before crtube is installed.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def replacing(path: Path) -> Iterator[Path]:
    """The temporary path the block writes ``path``'s new content to: renamed onto ``path`` when
    the block ends, removed when it raises."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)  # a full disk must not leave half files behind
        raise


def write_bytes(path: Path, data: bytes, *, sync: bool = False) -> None:
    """``data`` under ``path``, whole or not at all; ``sync`` puts it on disk before the rename."""
    with replacing(path) as tmp, open(tmp, "wb") as f:
        f.write(data)
        if sync:
            f.flush()
            os.fsync(f.fileno())
