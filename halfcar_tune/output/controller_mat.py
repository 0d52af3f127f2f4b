"""The export as a MATLAB ``.mat`` file (level 5, :func:`scipy.io.savemat`).

Variables: ``A0, B0, C, D, G`` (the law, as in ``controller.json``), ``A, B`` (the linear
controller ``A0 + G C``, ``B0 + G D``: ``ss(A, B, C, D, Ts)`` in MATLAB), ``Ts`` [s],
``delay_samples``, ``max_force`` [N], ``inputs``, ``input_units``, ``outputs`` (cell arrays of
char), ``hankel``, ``scenario``, ``kind``, ``model_digest``, ``version`` and ``metadata`` (the
whole ``controller.json`` as text, for ``jsondecode``).
"""

from __future__ import annotations

import io
import json

import numpy as np

from halfcar_tune.output.export import ControllerExport

__all__ = ["controller_mat"]


def _cells(names: tuple[str, ...]) -> np.ndarray:
    out = np.empty((len(names), 1), dtype=object)
    for i, n in enumerate(names):
        out[i, 0] = n
    return out


def controller_mat(ex: ControllerExport, metadata: dict[str, object]) -> bytes:
    """The bytes of ``controller.mat`` for ``ex``; ``metadata`` (the content of
    ``controller.json``) is stored as the text variable ``metadata``."""
    from scipy.io import savemat

    from halfcar_tune import __version__

    law = ex.law
    A, B, _, _ = law.linear()
    buf = io.BytesIO()
    savemat(buf, {
        "A0": law.A0, "B0": law.B0, "C": law.C, "D": law.D, "G": law.G, "A": A, "B": B,
        "Ts": float(law.sample_time), "delay_samples": float(law.delay_samples),
        "max_force": np.asarray(law.max_force, dtype=float).reshape(1, -1),
        "inputs": _cells(law.inputs), "input_units": _cells(law.input_units),
        "outputs": _cells(law.outputs), "hankel": np.asarray(ex.hankel, dtype=float),
        "scenario": ex.scenario, "kind": ex.kind, "model_digest": ex.digest,
        "version": __version__, "realisation": law.realisation,
        "metadata": json.dumps(metadata),
    }, do_compression=True, oned_as="column")
    return buf.getvalue()
