"""Writing output files so that a failure loses nothing already written and says which file.

A write that fails for want of space (ENOSPC) or quota (EDQUOT) raises an OSError that names
no file: `write()` and `flush()` know only a descriptor. Every writer of the package goes
through `naming`, so the message a user sees ("<path>: No space left on device") says which
file could not be written. The standard library has no atomic replace-with-content helper;
`atomic_write` is the usual temporary file, fsync and `os.replace`.
"""

import contextlib
import math
import os
import uuid
from pathlib import Path

import numpy as np


@contextlib.contextmanager
def naming(path):
    """Re-raises an OSError that names no file as the same error naming ``path``."""
    try:
        yield
    except OSError as e:
        if e.filename is None and e.errno is not None:
            raise OSError(e.errno, e.strerror or str(e), os.fspath(path)) from e
        raise


def atomic_write(path, data):
    """Write ``data`` (bytes or str) to ``path`` via a temp file + ``os.replace``.

    The temp file is created with ``os.open(..., 0o666)`` (not ``mkstemp``) so
    the final file gets the usual umask-derived permissions, and it lives in
    the same directory so the rename never crosses file systems. On any failure
    the temp file is removed and an earlier ``path`` is left as it was.
    """
    path = os.fspath(path)
    if isinstance(data, str):
        data = data.encode("utf-8")
    tmp = "%s.%d.%s.tmp" % (path, os.getpid(), uuid.uuid4().hex[:8])
    with naming(path):
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())  # survive a power loss, not just a kill
            os.replace(tmp, path)
        except BaseException:
            try:
                os.unlink(tmp)
            except OSError:
                pass
            raise


def json_safe(o):
    """A copy that `json.dumps` writes as standard JSON: non-finite floats become None (null;
    Python's `Infinity` and `NaN` are not JSON, and other readers refuse them), numpy scalars
    and arrays plain numbers and lists, paths strings."""
    if isinstance(o, dict):
        return {str(k): json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_safe(v) for v in o]
    if isinstance(o, (float, np.floating)):
        f = float(o)
        return f if math.isfinite(f) else None
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.ndarray):
        return json_safe(o.tolist())
    if isinstance(o, Path):
        return str(o)
    return o
