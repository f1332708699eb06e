"""The bag errors (one base class, :class:`BagError`) and how an OSError is worded in them."""
from __future__ import annotations

import errno


class BagError(RuntimeError):
    """A bag cannot be created, written, read or recovered. The message names the path and cause."""


class BagExistsError(BagError):
    """The bag path exists already; nothing was touched."""


class BagCorruptError(BagError):
    """A file is not an MCAP file, or is damaged beyond what the operation tolerates."""


class BagWriteError(BagError):
    """Writing failed (disk full, I/O error). What was flushed before the error is kept on disk."""


class UnknownTypeError(BagError):
    """No message definition (.msg) is installed for a type, so it cannot be recorded."""


def os_error_text(exc: OSError) -> str:
    """``"<strerror> (<ENAME>)"`` of an OSError, the wording of the bag errors."""
    name = errno.errorcode.get(exc.errno or 0, "")
    return f"{exc.strerror or exc}" + (f" ({name})" if name else "")
