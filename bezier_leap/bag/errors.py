"""The bag errors (one base class, :class:`BagError`) and how an OSError is worded in them."""
from __future__ import annotations

import errno

from bezier_leap.safe_files import UnsafePathError


class BagError(RuntimeError):
    """A bag cannot be created, written, read or recovered. The message names the path and cause."""


class BagExistsError(BagError):
    """The bag path exists already; nothing was touched."""


class BagCorruptError(BagError):
    """A file is not an MCAP file, or is damaged beyond what the operation tolerates."""


class BagMetadataError(BagCorruptError):
    """metadata.yaml is damaged or crafted (unparsable, refused YAML, a field of the wrong type)."""


class BagWriteError(BagError):
    """Writing failed (disk full, I/O error). What was flushed before the error is kept on disk."""


class UnknownTypeError(BagError):
    """No message definition (.msg) is installed for a type, so it cannot be recorded."""


def os_error_text(exc: OSError) -> str:
    """``"<strerror> (<ENAME>)"`` of an OSError, the wording of the bag errors (prefixed with the
    file name for a refused symlink)."""
    name = errno.errorcode.get(exc.errno or 0, "")
    text = f"{exc.strerror or exc}" + (f" ({name})" if name else "")
    # a refused path is not the one the caller names in its message: say which it was
    return f"{exc.filename}: {text}" if isinstance(exc, UnsafePathError) and exc.filename else text
