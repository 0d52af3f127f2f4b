"""Writing an export: ``controller.json``, the C header, the test vectors, a MATLAB file and
an FMU, as one set.

The content comes from :func:`~halfcar_tune.output.export.build_export` (checked there); this
module lays it out: :func:`controller_dict` is ``controller.json`` (the law in its balanced
realisation, the metadata, the conventions, the float32 check), :func:`vectors_dict` the test
vectors, :mod:`~halfcar_tune.output.controller_c` the header,
:mod:`~halfcar_tune.output.controller_mat` the ``.mat`` file and
:mod:`~halfcar_tune.output.fmu` the FMU. Numbers are written with 17 significant digits.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from halfcar_tune.errors import OutputError
from halfcar_tune.output.export import (
    CONVENTIONS,
    LOOP_SECONDS,
    ControllerExport,
    finite,
    sensor_description,
)

__all__ = ["FORMAT", "ControllerFiles", "check_target", "controller_dict", "vectors_dict",
           "write_controller"]

FORMAT = "halfcar-tune-controller/2"
"""The layout of ``controller.json`` (2: the law with its clip and anti-windup, balanced)."""

EQUATIONS = (
    "v[k] = C x[k] + D y[k]  (demand, N)",
    "u[k] = clip(v[k], -max_force, +max_force)  (command sent, N)",
    "x[k+1] = A0 x[k] + B0 y[k] + G u[k]  (the state is fed the command applied)",
    "u[k] acts from sample k + delay_samples, held over the sample",
)


def _matrix(M: np.ndarray) -> list[list[float]]:
    out: list[list[float]] = np.asarray(M, dtype=float).tolist()
    return out


def controller_dict(ex: ControllerExport, *, files: dict[str, str | None]) -> dict[str, Any]:
    """The content of ``controller.json``; ``files`` names the other files of the set."""
    from halfcar_tune import __version__

    law = ex.law
    p = ex.precision
    return {
        "format": FORMAT,
        "generator": {"name": "halfcar-tune", "version": __version__},
        "kind": ex.kind, "scenario": ex.scenario, "model_digest": ex.digest,
        "design": ex.design, "source": ex.source,
        "sample_time": law.sample_time, "delay_samples": law.delay_samples,
        "max_force": [float(v) for v in law.max_force],
        "inputs": [{"name": n, "unit": u, "noise_density": ex.noise.get(n, 0.0),
                    "measures": sensor_description(n)}
                   for n, u in zip(law.inputs, law.input_units, strict=True)],
        "outputs": [{"name": n, "unit": u, "acts": f"the force command of actuator {n} "
                     "(conventions.force)"}
                    for n, u in zip(law.outputs, law.output_units, strict=True)],
        "conventions": dict(CONVENTIONS),
        "law": {"equations": list(EQUATIONS), "realisation": law.realisation,
                "states": law.states,
                "hankel_singular_values": [float(v) for v in ex.hankel],
                "A0": _matrix(law.A0), "B0": _matrix(law.B0), "C": _matrix(law.C),
                "D": _matrix(law.D), "G": _matrix(law.G)},
        "precision": {
            "check": "the exported realisation replayed on the sensor records of the "
                     "verification roads, against the design's realisation in float64",
            "roads": list(p.roads), "samples": p.samples,
            "float64_error_N": list(p.float64), "float32_error_N": list(p.float32),
            "design_realisation_float32_error_N": list(p.design_float32),
            "saturated_fraction": p.saturated,
            "closed_loop_check": "the exported realisation with the sampled linear car in "
                                 f"closed loop, {LOOP_SECONDS:g} s of the random road, the "
                                 "clip acting, against the design's realisation in float64",
            "closed_loop_float32_error_N": list(p.loop_float32),
            "closed_loop_float64_error_N": list(p.loop_float64),
            "controller_spectral_radius": p.controller_radius,
            "controller_stable": p.controller_stable},
        "x90": {k: finite(v) for k, v in ex.x90.items()},
        "spectral_radius": ex.spectral_radius,
        "files": dict(files),
    }


def vectors_dict(ex: ControllerExport) -> dict[str, Any]:
    """The content of ``controller_vectors.json``: for each road, the sensor samples from
    rest and the commands of each precision, with the tolerance an implementation meets."""
    v = ex.vectors
    return {
        "format": FORMAT, "inputs": list(ex.law.inputs), "outputs": list(ex.law.outputs),
        "start": "init() (zero state), then one step() per row",
        "compare": "a double implementation with u_float64 within tolerance_float64_N; a "
                   "float one with u_float64 within tolerance_float32_N (u_float32 is "
                   "halfcar-tune's own float run, for reference)",
        "tolerance_float64_N": v.tolerance_float64,
        "tolerance_float32_N": v.tolerance_float32,
        "sequences": [{"road": name, "y": _matrix(y), "u_float64": _matrix(u64),
                       "u_float32": _matrix(u32)}
                      for name, y, u64, u32 in zip(v.segments, v.y, v.u_float64, v.u_float32,
                                                   strict=True)],
    }


@dataclass(frozen=True)
class ControllerFiles:
    """The files :func:`write_controller` wrote.

    Attributes
    ----------
    written : tuple of Path
        Every file of the set, ``controller.json`` first.
    replaced : tuple of str
        The names of the files of an earlier export that this one replaced.
    skipped : tuple of str
        Files of the set not written, each with the reason (the FMU without a C compiler).
    removed : tuple of str
        Files of an earlier export that this set has not, removed (an FMU that would
        otherwise stand beside another design's files).
    """

    written: tuple[Path, ...]
    replaced: tuple[str, ...]
    skipped: tuple[str, ...] = ()
    removed: tuple[str, ...] = ()

    @property
    def json(self) -> Path:
        """``controller.json``."""
        return self.written[0]


def check_target(path: Path) -> None:
    """Refuse to write ``path`` if it is a symbolic link or exists and is not a regular file
    (:class:`OutputError`)."""
    if path.is_symlink():
        raise OutputError(f"{path} is a symbolic link: the controller is never written "
                          "through one (remove it, or choose another --out)")
    if path.exists() and not path.is_file():
        raise OutputError(f"cannot write the controller to {path}: it exists and is not a "
                          "regular file")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _temporary(folder: Path, name: str, content: str | bytes) -> Path:
    """``content`` in a new temporary file of ``folder`` (flushed to disk); removed again if
    the write fails."""
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
    try:
        os.fchmod(fd, 0o666 & ~_umask())  # a file of the folder's team, not mkstemp's 0600
        with os.fdopen(fd, "wb") as f:
            f.write(content.encode("utf-8") if isinstance(content, str) else content)
            f.flush()
            os.fsync(f.fileno())
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return Path(tmp)


def _write_set(folder: Path, contents: tuple[tuple[Path, str | bytes], ...]) -> None:
    """Write each ``(path, content)`` as one set: every content to a temporary file of
    ``folder`` first, then the renames in order; if a rename fails, the files already
    renamed are put back as they were (the old file restored from a hard link, or a new one
    removed).

    Raises
    ------
    OutputError
        A write or a rename failed (the old files are as they were; no temporary is left).
    """
    temps: list[tuple[Path, Path]] = []
    backups: list[tuple[Path, Path | None]] = []
    try:
        for path, content in contents:
            temps.append((_temporary(folder, path.name, content), path))
        for tmp, path in temps:
            backup: Path | None = None
            if path.exists():
                backup = Path(tempfile.mktemp(prefix=f".{path.name}.", suffix=".old",
                                              dir=folder))
                os.link(path, backup)
            try:
                os.replace(tmp, path)
            except OSError as exc:
                if backup is not None:
                    backup.unlink(missing_ok=True)
                for done, old in reversed(backups):
                    if old is not None:
                        os.replace(old, done)
                    else:
                        done.unlink(missing_ok=True)
                backups.clear()
                raise OutputError(f"cannot write the controller to {path}: "
                                  f"{exc.strerror or exc}") from None
            backups.append((path, backup))
    except OSError as exc:
        raise OutputError(f"cannot write the controller to {folder}: "
                          f"{exc.strerror or exc}") from None
    finally:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        for _, old in backups:
            if old is not None:
                old.unlink(missing_ok=True)


NAMES = ("controller.json", "controller.h", "controller_vectors.json", "controller.mat",
         "controller.fmu")
"""The files of an export, in the order they are written (the JSON, which names the
others, last)."""


def write_controller(folder: Path, ex: ControllerExport, *, precision: str = "float64",
                     prefix: str = "lqg", fmu: bool = True) -> ControllerFiles:
    """Write the export ``ex`` into ``folder`` (created), as one set: ``controller.json``,
    ``controller.h`` (in ``precision``, C names starting ``prefix``),
    ``controller_vectors.json``, ``controller.mat`` and, with ``fmu`` and a C compiler,
    ``controller.fmu``.

    Every file is first written in full to a temporary file in ``folder``, then renamed over
    the old one (:func:`_write_set`): a failed or cut-short write (a full disk, ``ulimit
    -f``) or a failed rename leaves the old set as it was, no temporary file, and no folder
    this call made. No file is ever written through a symbolic link.

    Raises
    ------
    OutputError
        The folder or a file cannot be written, ``folder`` is a dangling symbolic link, or a
        file is a symbolic link or not a regular file (nothing is written).
    ParameterError
        An unknown ``precision`` or a bad ``prefix``.
    """
    from halfcar_tune.output.controller_c import controller_header
    from halfcar_tune.output.controller_mat import controller_mat

    paths = {n: folder / n for n in NAMES}
    if folder.is_symlink() and not folder.exists():
        raise OutputError(f"--out {folder} is a symbolic link to {os.readlink(folder)}, "
                          "which does not exist")
    if folder.exists() and not folder.is_dir():
        raise OutputError(f"--out {folder} exists and is not a folder")
    for path in paths.values():
        check_target(path)
    comment = header_comment(ex)
    header = controller_header(ex.law, prefix=prefix, precision=precision, comment=comment)
    skipped: list[str] = []
    fmu_bytes: bytes | None = None
    if fmu:
        from halfcar_tune.output.fmu import FmuUnavailable, controller_fmu

        try:
            fmu_bytes = controller_fmu(ex, header, prefix=prefix, comment=comment)
        except FmuUnavailable as exc:
            skipped.append(f"controller.fmu ({exc})")
    files = {"header": "controller.h", "header_precision": precision,
             "vectors": "controller_vectors.json", "mat": "controller.mat",
             "fmu": "controller.fmu" if fmu_bytes is not None else None}
    content = controller_dict(ex, files=files)
    contents: list[tuple[Path, str | bytes]] = [
        (paths["controller.h"], header),
        (paths["controller_vectors.json"], json.dumps(vectors_dict(ex)) + "\n"),
        (paths["controller.mat"], controller_mat(ex, content)),
    ]
    if fmu_bytes is not None:
        contents.append((paths["controller.fmu"], fmu_bytes))
    contents.append((paths["controller.json"], json.dumps(content, indent=1) + "\n"))
    created = [p for p in (folder, *folder.parents) if not p.exists()]  # deepest first
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        _remove_empty(created)
        raise OutputError(f"cannot create the folder {folder}: {exc.strerror or exc}") from None
    stale = [p for p in paths.values() if p.exists() and all(p != q for q, _ in contents)]
    try:
        replaced = tuple(p.name for p, _ in contents if p.exists())
        _write_set(folder, tuple(contents))
    except BaseException:
        _remove_empty(created)  # the folders this call made, empty again
        raise
    for p in stale:  # an earlier export's file this set has not (its FMU): not this design's
        try:
            p.unlink()
        except OSError as exc:
            raise OutputError(f"cannot remove the earlier export's {p}: "
                              f"{exc.strerror or exc}") from None
    order = [paths["controller.json"]] + [p for p, _ in contents[:-1]]
    return ControllerFiles(written=tuple(order), replaced=replaced, skipped=tuple(skipped),
                           removed=tuple(p.name for p in stale))


def _remove_empty(folders: list[Path]) -> None:
    """Remove each of ``folders`` (deepest first) that is empty."""
    for f in folders:
        try:
            f.rmdir()
        except OSError:
            return


def header_comment(ex: ControllerExport) -> str:
    """The metadata lines of the header's opening comment."""
    from halfcar_tune import __version__

    src = ex.source or {}
    lines = [
        f"halfcar-tune {__version__}, {FORMAT}; kind {ex.kind}; scenario {ex.scenario}; "
        f"model digest {ex.digest}",
        f"source: study {src.get('study')!s}, trial {src.get('trial')!s}" if src else
        "source: weights given directly",
        f"max_force {ex.law.max_force[0]:g} N, {ex.law.max_force[1]:g} N",
        f"float32 error: {max(ex.precision.loop_float32):.3g} N in closed loop, "
        f"{max(ex.precision.float32):.3g} N replaying the verification roads (design "
        f"realisation: {max(ex.precision.design_float32):.3g} N)",
        *(f"{k}: {v}" for k, v in CONVENTIONS.items()),
        "See controller.json for the sensors' noise, the design and the checks.",
    ]
    return "\n".join(lines)
