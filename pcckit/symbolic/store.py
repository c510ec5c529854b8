"""The on-disk store of a model's CasADi functions, so that a process need not build them again.

Building the expressions of `ModelFunctions` takes a tenth of a second or more per function; loading
a serialised one takes about a millisecond. The store is an entry of pcckit's cache folder
(`pcckit.cache`), ``pcckit-fns-<key>``, whose key is the digest of everything the functions are
made from: the model's canonical content, the CasADi version and the Python sources of
pcckit.geometry, pcckit.model and pcckit.symbolic. Each function is one file holding the sha256
of its serialised text and the text; a file whose checksum does not match is built again and
replaced, never loaded. Files are written to a temporary name and renamed into place, so
processes that share the store never see half a file. The store is an optimisation only: when
the cache folder cannot be used (not private, not writable), functions are built in memory as
if there were none."""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
import zipfile
from functools import cached_property, lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from pcckit.cache import CacheError, digest, entry_name, prepare_root, sources_digest
from pcckit.model.robot import RobotModel

HEADER = b"pcckit-casadi-function 1\n"


@lru_cache(maxsize=None)
def _sources_key() -> str:
    package = Path(__file__).resolve().parent.parent
    return sources_digest(*(package / name for name in ("geometry", "model", "symbolic")))


class FunctionStore:
    """The stored functions of one model (``folder``, an entry of the cache)."""

    def __init__(self, folder: Path):
        self.folder = Path(folder)

    @classmethod
    def for_model(cls, model: RobotModel) -> FunctionStore | None:
        """The store of ``model``'s functions, or None when the cache folder cannot be used."""
        try:
            root = prepare_root()
        except CacheError:
            return None
        key = digest(model.content_sha256, ca.__version__, _sources_key())
        return cls(root / entry_name("fns", key))

    def _path(self, name: str, ext: str) -> Path:
        if not name.isidentifier():
            raise ValueError(f"not a stored name: {name!r}")
        return self.folder / f"{name}.{ext}"

    def _read(self, name: str, ext: str) -> bytes | None:
        """The checked content of file ``name.ext``, or None when it is missing or broken."""
        try:
            data = self._path(name, ext).read_bytes()
        except OSError:
            return None
        if not data.startswith(HEADER):
            return None
        checksum, sep, content = data[len(HEADER):].partition(b"\n")
        if not sep or hashlib.sha256(content).hexdigest().encode() != checksum:
            return None
        return content

    def _write(self, name: str, ext: str, content: bytes) -> None:
        """``content`` as file ``name.ext``, atomically; a store that cannot be written is left alone."""
        data = HEADER + hashlib.sha256(content).hexdigest().encode() + b"\n" + content
        try:
            self.folder.mkdir(mode=0o700, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=f".pcckit-tmp-{name}-")
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                os.replace(tmp, self._path(name, ext))
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError:
            pass

    def load(self, name: str) -> ca.Function | None:
        """The stored function ``name``, or None when it is missing or its file is broken."""
        text = self._read(name, "casadi")
        if text is None:
            return None
        try:
            fn = ca.Function.deserialize(text.decode())
        except (RuntimeError, UnicodeDecodeError):
            return None
        return fn if fn.name() == name else None

    def save(self, name: str, fn: ca.Function) -> None:
        """Store ``fn`` as ``name``."""
        self._write(name, "casadi", fn.serialize().encode())

    def load_arrays(self, name: str) -> dict[str, np.ndarray] | None:
        """The stored arrays ``name`` (numpy's .npz, no pickles), or None when missing or broken."""
        content = self._read(name, "npz")
        if content is None:
            return None
        try:
            with np.load(io.BytesIO(content), allow_pickle=False) as npz:
                return {key: npz[key] for key in npz.files}
        except (OSError, ValueError, zipfile.BadZipFile):
            return None

    def save_arrays(self, name: str, arrays: dict[str, np.ndarray]) -> None:
        """Store ``arrays`` as ``name``."""
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        self._write(name, "npz", buf.getvalue())


class stored(cached_property):
    """A `cached_property` of a CasADi function that is loaded from the owner's ``store`` when
    there, and saved to it when built."""

    def __get__(self, owner, cls=None):
        if owner is None:
            return self
        fn = owner.__dict__.get(self.attrname)
        if fn is None:
            store = owner.store
            fn = store.load(self.attrname) if store is not None else None
            if fn is None:
                fn = self.func(owner)
                if store is not None:
                    store.save(self.attrname, fn)
            owner.__dict__[self.attrname] = fn
        return fn
