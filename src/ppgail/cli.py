"""User errors as one line: the wrapper of every Hydra main (``train.py``, ``ppgail.stages.*``).

    @hydra.main(config_path=str(CONF_DIR), config_name="train", version_base="1.3")
    @user_errors
    def main(cfg): run(cfg)

A *user error* (a bad config value, a tracks file that is not one, an artefact built from
another config, ...: the typed errors listed in :data:`USER_ERRORS`) prints one line
``error: <message>`` naming the key or file and what was expected, and exits with status 1,
without a traceback. Anything else is a bug and keeps its traceback. ``HYDRA_FULL_ERROR=1``
or ``PPGAIL_DEBUG=1`` re-raise user errors too (full traceback).
"""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Any

# "module:Class" of the project's typed input errors (imported only when an error happens)
USER_ERRORS = (
    "ppgail.config:ConfigError",
    "ppgail.data.fingerprint:FingerprintError",
    "ppgail.data.schema:TracksError",
    "ppgail.data.checks:DatasetError",
    "ppgail.models.checkpoint:CheckpointError",
    "ppgail.video.detections:DetectionsError",
    "ppgail.video.render:RenderError",
    "ppgail.video.deepsort:TrackError",
    "ppgail.video.roi:RoiError",
    "ppgail.video.io:VideoError",
    "ppgail.video.evaluate:EvalError",
    "ppgail.video.detectors.threshold:ThresholdError",
    "ppgail.video.detectors.yolo:YoloError",
    "ppgail.video.labels:LabelError",
    "ppgail.stages.evaluate:EvaluateError",
    "ppgail.train.gail:NonFiniteError",
    "ppgail.train.gradcommon:NonFiniteError",
    "ppgail.train.run_state:ResumeError",
)


def _loaded_class(spec: str) -> type | None:
    """The class of ``spec`` when its module is already imported (an error of a module that
    was never imported cannot have been raised), else None."""
    mod_name, cls_name = spec.split(":")
    mod = sys.modules.get(mod_name)
    if mod is None:
        return None
    return getattr(mod, cls_name, None)


def is_user_error(err: BaseException) -> bool:
    """Whether ``err`` is one of :data:`USER_ERRORS` (or a subclass)."""
    classes = tuple(c for c in (_loaded_class(s) for s in USER_ERRORS) if c is not None)
    return bool(classes) and isinstance(err, classes)


def debug() -> bool:
    """Full tracebacks requested (``HYDRA_FULL_ERROR=1`` or ``PPGAIL_DEBUG=1``)."""
    return any(os.environ.get(k, "").strip() not in ("", "0", "false", "False")
               for k in ("HYDRA_FULL_ERROR", "PPGAIL_DEBUG"))


def one_line(err: BaseException) -> str:
    """``error: <message>`` on one line (newlines of the message joined)."""
    msg = " ".join(str(err).split()) or type(err).__name__
    return f"error: {msg}"


def user_errors(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Wrap a Hydra task function: user errors -> one line on stderr, exit status 1."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except Exception as err:  # noqa: BLE001 - filtered just below
            if debug() or not is_user_error(err):
                raise
            print(one_line(err), file=sys.stderr, flush=True)
            raise SystemExit(1) from None

    return wrapper

