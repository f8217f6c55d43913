"""numba for this project's compiled kernels, with a cache directory the process can write.

numba's ``cache=True`` needs a writable directory even to load a cached kernel (it probes it
first): next to the source when the package may be written (a checkout, a user's venv), else
NUMBA_CACHE_DIR. An install the service user cannot write (a system site-packages, a container)
would otherwise fail at import with "cannot cache function ... no locator available"; then, unless
NUMBA_CACHE_DIR is set (the docker image sets it to kernels compiled at build time), the kernels
are cached in a per-user directory under the system's temporary directory. Import ``numba`` from
here, before anything else imports it: numba reads the variable when it is first imported.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

_PACKAGES = Path(__file__).resolve().parent.parent
if "NUMBA_CACHE_DIR" not in os.environ and not os.access(_PACKAGES / "vehicle_sim", os.W_OK):
    os.environ["NUMBA_CACHE_DIR"] = str(Path(tempfile.gettempdir()) / f"mhg-numba-cache-{os.getuid()}")

import numba  # noqa: E402 - after the cache directory is chosen

__all__ = ["numba"]
