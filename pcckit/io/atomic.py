"""Files written whole or not at all: written beside their target, then moved onto it."""

from __future__ import annotations

import os
import secrets
from pathlib import Path


def temp_beside(path: str | Path) -> tuple[int, str]:
    """(descriptor, name) of a new file in ``path``'s folder, made with O_EXCL and the mode open()
    gives (0666 less the umask), to be moved onto ``path`` when complete."""
    path = Path(path)
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{secrets.token_hex(6)}.tmp"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), str(tmp)
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {path}")


def write_atomic(path: str | Path, text: str | bytes) -> None:
    """Write ``text`` (UTF-8) or bytes to ``path`` through a temporary file in the same folder and
    a rename."""
    fd, tmp = temp_beside(path)
    try:
        with (os.fdopen(fd, "wb") if isinstance(text, bytes) else os.fdopen(fd, "w", encoding="utf-8")) as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
