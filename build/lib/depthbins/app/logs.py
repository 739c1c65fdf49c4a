"""One log, printed once: Lightning's console handlers give way to Hydra's, and its advertising
tips are dropped.

Lightning installs its own stream handler on ``lightning.pytorch`` / ``lightning.fabric`` when it is
imported before logging is configured, and Hydra then configures the root logger: every INFO line
appeared twice (``INFO: …`` and ``[time][logger][INFO] - …``). :func:`single_log` removes
Lightning's handlers so its records reach Hydra's (console and ``<run>/train.log``) once, and filters
the "💡 Tip: … try installing …" lines Lightning prints in every run.
"""

from __future__ import annotations

import logging

LIGHTNING_LOGGERS = ("lightning", "lightning.pytorch", "lightning.fabric", "pytorch_lightning", "lightning_fabric")
TIP_PREFIX = "💡 Tip"


class _NoTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not str(record.getMessage()).startswith(TIP_PREFIX)


_NO_TIPS = _NoTips()


def single_log() -> None:
    """Apply the above (idempotent); call after Hydra configured logging."""
    root_has_handlers = logging.getLogger().hasHandlers()
    for name in LIGHTNING_LOGGERS:
        logger = logging.getLogger(name)
        if root_has_handlers:
            for handler in list(logger.handlers):
                logger.removeHandler(handler)
            logger.propagate = True
    for name in ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero", "lightning.pytorch", "lightning.fabric"):
        logger = logging.getLogger(name)
        if _NO_TIPS not in logger.filters:
            logger.addFilter(_NO_TIPS)
    for handler in logging.getLogger().handlers:  # records of other Lightning loggers that reach the root
        if _NO_TIPS not in handler.filters:
            handler.addFilter(_NO_TIPS)
