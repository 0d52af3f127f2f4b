"""Reading an exported ``controller.json`` back as the law it holds, checked."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_tune.compute.controller_law import ControllerLaw
from halfcar_tune.errors import ParameterError

__all__ = ["load_controller"]


def _matrix(law: dict[str, Any], name: str, shape: tuple[int, int], source: str
            ) -> np.ndarray:
    try:
        M = np.array(law[name], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise ParameterError(f"{source}: law.{name} is missing or not a matrix of numbers"
                             ) from None
    if M.size == 0 and 0 in shape:
        return np.zeros(shape)
    if M.shape != shape or not np.all(np.isfinite(M)):
        raise ParameterError(f"{source}: law.{name} must be a finite {shape[0]} x {shape[1]} "
                             f"matrix, got shape {M.shape}")
    return M


def load_controller(path: str | Path) -> ControllerLaw:
    """The law of an exported ``controller.json`` (:mod:`halfcar_tune.output.controller`).

    Raises
    ------
    ParameterError
        The file cannot be read, is not an export of this format, or a matrix, the sample
        time, the delay or ``max_force`` is missing, of the wrong shape or not finite (the
        message names the file and the entry).
    """
    from halfcar_tune.output.controller import FORMAT
    from halfcar_tune.output.files import read_small_text

    source = str(path)
    try:
        text = read_small_text(path, source)
    except OSError as exc:
        raise ParameterError(f"cannot read {source}: {exc.strerror or exc}") from None
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    try:
        data = json.loads(text)
    except ValueError as exc:
        raise ParameterError(f"{source} is not JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ParameterError(f"{source} is not a halfcar-tune controller export ({FORMAT})")
    try:
        law = data["law"]
        n = law["states"]
        names = tuple(str(i["name"]) for i in data["inputs"])
        units = tuple(str(i["unit"]) for i in data["inputs"])
        outputs = tuple(str(o["name"]) for o in data["outputs"])
        T = float(data["sample_time"])
        d = data["delay_samples"]
        mf = np.array(data["max_force"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise ParameterError(f"{source}: an entry of the export is missing or malformed"
                             ) from None
    def whole(v: object) -> bool:
        return isinstance(v, int) and not isinstance(v, bool) and v >= 0

    if (not isinstance(data["sample_time"], float | int) or isinstance(data["sample_time"], bool)
            or not (math.isfinite(T) and T > 0)):
        raise ParameterError(f"{source}: sample_time must be a positive number of seconds")
    if not whole(d) or not whole(n):
        raise ParameterError(f"{source}: delay_samples and law.states must be whole numbers "
                             ">= 0")
    if len(outputs) != 2:
        raise ParameterError(f"{source}: the controller must have two outputs (f1, f2), got "
                             f"{len(outputs)}")
    if mf.shape != (2,) or not np.all(np.isfinite(mf) & (mf > 0)):
        raise ParameterError(f"{source}: max_force must be two positive forces [N]")
    ny = len(names)
    return ControllerLaw(
        A0=_matrix(law, "A0", (n, n), source), B0=_matrix(law, "B0", (n, ny), source),
        C=_matrix(law, "C", (2, n), source), D=_matrix(law, "D", (2, ny), source),
        G=_matrix(law, "G", (n, 2), source), max_force=mf, sample_time=T, delay_samples=d,
        inputs=names, input_units=units, outputs=outputs,
        realisation=str(law.get("realisation", "balanced")))
