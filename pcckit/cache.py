"""pcckit's cache folder: where it is, the check that it is private, and the names of its entries.

Every entry is content-addressed: its name holds a digest of everything it was made from, so a
changed input gives a new entry and never reuses an old one. The C backend keeps its generated C
and its compiled libraries here (`pcckit.native.cbuild`), the Python backend its CasADi functions
(`pcckit.symbolic.store`). ``$PCCKIT_CACHE`` overrides the folder (default
``$XDG_CACHE_HOME/pcckit``, else ``~/.cache/pcckit``)."""

from __future__ import annotations

import hashlib
import json
import os
import re
import stat
import tempfile
from pathlib import Path

#: the kinds of entry: generated C, a compiled library, a model's CasADi functions
KINDS = ("gen", "lib", "fns")
ENTRY = re.compile(r"pcckit-(gen|lib|fns)-[0-9a-f]{32}")
#: a temporary folder of a build of ``entry`` (group 1), left behind when the build was killed
TEMPORARY = re.compile(r"\.pcckit-tmp-(pcckit-(?:gen|lib|fns)-[0-9a-f]{32})-.*")


class CacheError(RuntimeError):
    """The cache folder cannot be used (the message says why and what to do)."""


def cache_dir() -> Path:
    base = os.environ.get("PCCKIT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache"), "pcckit")
    return Path(base)


def digest(*parts) -> str:
    """sha256 over ``parts`` (bytes as they are, anything else as sorted-key JSON)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part if isinstance(part, bytes) else json.dumps(part, sort_keys=True).encode())
        h.update(b"\0")
    return h.hexdigest()


def sources_digest(*folders: Path) -> str:
    """sha256 over the Python sources (``*.py``) of ``folders``, by name and content."""
    h = hashlib.sha256()
    for folder in folders:
        for f in sorted(Path(folder).glob("*.py")):
            h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()


def entry_name(kind: str, key: str) -> str:
    """The entry of ``kind`` for the content digest ``key``."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    return f"pcckit-{kind}-{key[:32]}"


def check_root_private(root: Path) -> None:
    """Refuse a cache root that another user could write into: one owned by someone else, or
    group- or world-writable (what is in it is loaded into this process, and the checksums
    beside it guard against corruption, not against another user)."""
    st = os.stat(root)
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise CacheError(f"cache folder {root} belongs to another user (uid {st.st_uid}): "
                         f"set PCCKIT_CACHE to a folder of your own")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheError(f"cache folder {root} is writable by others (mode {stat.S_IMODE(st.st_mode):o}): "
                         f"chmod 700 it, or set PCCKIT_CACHE to a private folder")


def prepare_root() -> Path:
    """The cache folder, made private (0700) if new, checked private and writable."""
    root = cache_dir()
    try:
        if not root.exists():
            root.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.mkdir(root, 0o700)  # private from the start
            except FileExistsError:  # another process made it meanwhile
                pass
        if not root.is_dir():
            raise NotADirectoryError(f"{root} is not a folder")
        check_root_private(root)
        probe = tempfile.NamedTemporaryFile(dir=root, prefix=".pcckit-probe-", delete=True)
        probe.close()
    except OSError as exc:
        raise CacheError(f"cache folder {root} cannot be used: {exc.strerror or exc} "
                         f"(set PCCKIT_CACHE to a writable folder)") from None
    return root
