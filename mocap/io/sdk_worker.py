"""The child process that talks to a real mocap system through libmotioncapture.

It runs in its own process because the Python binding holds the GIL inside ``connect``: a
dead host would freeze every thread of the publisher. The parent (sdk_bridge.py) reads what
this sends over a pipe and kills and restarts it when it falls silent. Messages:
  ("connected",)                          once connect returned
  ("frame", host_time_ns, [(name, (x, y, z), (w, x, y, z)), ...])   per frame
  ("error", text)                         connect or a frame raised; the process then exits
"""

from __future__ import annotations

import time
from multiprocessing.connection import Connection


def run_worker(kind: str, options: dict[str, str], conn: Connection) -> None:
    """Connect and stream frames until the parent goes away."""
    import motioncapture  # noqa: PLC0415 - imported here so only the child loads the SDK

    try:
        mocap = motioncapture.connect(kind, options)
        conn.send(("connected",))
        while True:
            mocap.waitForNextFrame()
            host_time_ns = time.monotonic_ns()
            bodies = [
                (
                    name,
                    tuple(float(v) for v in body.position),
                    (body.rotation.w, body.rotation.x, body.rotation.y, body.rotation.z),
                )
                for name, body in mocap.rigidBodies.items()
            ]
            conn.send(("frame", host_time_ns, bodies))
    except (BrokenPipeError, EOFError):
        return
    except RuntimeError as err:  # libmotioncapture reports connection and protocol trouble this way
        conn.send(("error", f"{kind}: {err}"))
