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

    source = str(path)
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except OSError as exc:
        raise ParameterError(f"cannot read {source}: {exc.strerror or exc}") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{source} is not JSON ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise ParameterError(f"{source} is not a halfcar-tune controller export ({FORMAT})")
    try:
        law = data["law"]
        n = int(law["states"])
        names = tuple(str(i["name"]) for i in data["inputs"])
        units = tuple(str(i["unit"]) for i in data["inputs"])
        outputs = tuple(str(o["name"]) for o in data["outputs"])
        T = float(data["sample_time"])
        d = data["delay_samples"]
        mf = np.array(data["max_force"], dtype=float)
    except (KeyError, TypeError, ValueError):
        raise ParameterError(f"{source}: an entry of the export is missing or malformed"
                             ) from None
    if not (math.isfinite(T) and T > 0) or not isinstance(d, int) or d < 0 or n < 0:
        raise ParameterError(f"{source}: sample_time, delay_samples or law.states is not "
                             "valid")
    if mf.shape != (2,) or not np.all(np.isfinite(mf) & (mf > 0)) or len(outputs) != 2:
        raise ParameterError(f"{source}: max_force must be two positive forces [N]")
    ny = len(names)
    return ControllerLaw(
        A0=_matrix(law, "A0", (n, n), source), B0=_matrix(law, "B0", (n, ny), source),
        C=_matrix(law, "C", (2, n), source), D=_matrix(law, "D", (2, ny), source),
        G=_matrix(law, "G", (n, 2), source), max_force=mf, sample_time=T, delay_samples=d,
        inputs=names, input_units=units, outputs=outputs,
        realisation=str(law.get("realisation", "balanced")))
