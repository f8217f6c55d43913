"""Process logs as text or JSON Lines, with the vehicle's name on every line (``-`` for the process)."""

from __future__ import annotations

import json
import logging
import time
from typing import Any

TEXT_FORMAT = "%(asctime)s %(name)s %(levelname)s [%(vehicle)s] %(message)s"


class _VehicleDefault(logging.Filter):
    """Lines logged without a vehicle carry ``-``, so every format can name the field."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not hasattr(record, "vehicle"):
            record.vehicle = "-"
        return True


class JsonLines(logging.Formatter):
    """One JSON object per line: time (ISO 8601 UTC), level, logger, vehicle, message."""

    def format(self, record: logging.LogRecord) -> str:
        row: dict[str, Any] = {
            "time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
            "level": record.levelname,
            "logger": record.name,
            "vehicle": getattr(record, "vehicle", "-"),
            "message": record.getMessage(),
        }
        if record.exc_info:
            row["exception"] = self.formatException(record.exc_info)
        return json.dumps(row)


def setup_logging(level: str, log_format: str) -> None:
    """The root handler on stderr, text or JSON; ``level`` may be changed later (SIGHUP)."""
    handler = logging.StreamHandler()
    handler.addFilter(_VehicleDefault())
    handler.setFormatter(JsonLines() if log_format == "json" else logging.Formatter(TEXT_FORMAT))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


def for_vehicle(logger: logging.Logger, name: str) -> logging.LoggerAdapter[logging.Logger]:
    """``logger`` with the vehicle's name on each line."""
    return logging.LoggerAdapter(logger, {"vehicle": name})
