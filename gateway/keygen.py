"""``python -m gateway.keygen PATH``: make a MAVLink 2 signing key file, mode 0600.

The file has PX4's layout (``/mavlink/mavlink-signing-key.bin`` on the SD card: a 32-byte
random key, then the wall clock as a uint64 LE signing timestamp), so the same file provisions
the gateway (``[mavlink] signing_key_file``), vehicle_sim and a real PX4 (copied to its SD card,
or sent with SETUP_SIGNING over a trusted link). It is created 0600 and never overwritten.
Exit 0 written, 2 refused (the file exists or cannot be made).
"""

from __future__ import annotations

import argparse
import os
import secrets
import sys
import time
from pathlib import Path

from mhg_common.mavlink_signing import key_file_bytes, timestamp_10us


def write_key_file(path: Path) -> None:
    """Create ``path`` (0600, exclusive) holding a fresh key; OSError if it exists or cannot be made."""
    data = key_file_bytes(secrets.token_bytes(32), timestamp_10us(time.time()))
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


def main(argv: list[str] | None = None) -> int:
    """Write one key file."""
    parser = argparse.ArgumentParser(prog="python -m gateway.keygen", description=__doc__)
    parser.add_argument("path", type=Path, help="the key file to create (refused if it exists)")
    args = parser.parse_args(argv)
    try:
        write_key_file(args.path)
    except OSError as err:
        print(f"gateway.keygen: cannot create {args.path}: {err.strerror}", file=sys.stderr)
        return 2
    print(f"wrote a signing key to {args.path} (mode 600)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
