"""The plots, drawn from hand-built data: what each one shows."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from halfcar_tune.model.road import ISO8608_CLASSES, RoadParams
from halfcar_tune.output import plots
from halfcar_tune.study.views.report_data import RoadSpectrum


@pytest.fixture
def figures(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Any]]:
    """The figures the plot functions draw, kept open (and still written)."""
    kept: list[Any] = []

    def keep(fig, path: Path) -> Path:
        fig.canvas.draw()
        kept.append(fig)
        fig.savefig(path, dpi=50, format="png")
        return path

    monkeypatch.setattr(plots, "_save", keep)
    yield kept
    for fig in kept:
        plots.plt.close(fig)


def _trials() -> tuple[pd.DataFrame, pd.DataFrame]:
    rng = np.random.default_rng(0)
    n = 60
    df = pd.DataFrame({"number": range(n), "state": "COMPLETE",
                       "comfort": 10 ** rng.uniform(-1.3, 0.8, n),
                       "handling": 10 ** rng.uniform(-1.5, -0.6, n),
                       "force": 10 ** rng.uniform(-0.7, 0.6, n)})
    df["feasible"] = (df.comfort <= 1) & (df.force <= 1)
    return df, df[df.feasible].head(5)


def _lines_at(ax, *, x: float | None = None, y: float | None = None) -> int:
    out = 0
    for line in ax.get_lines():
        xd, yd = np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float)
        if (x is not None and np.all(xd == x)) or (y is not None and np.all(yd == y)):
            out += 1
    return out


def test_pareto_has_limit_lines_minor_labels_and_one_legend(figures, tmp_path: Path) -> None:
    trials, front = _trials()
    plots.pareto_figure(trials, front, {"Table 5 CM": (1.66, 0.033, 0.32),
                                        "Table 5 ADM": (0.46, 0.039, 0.48)},
                        tmp_path / "p.png", title="t")
    (fig,) = figures
    a0, a1, a2 = fig.axes
    assert _lines_at(a0, x=1.0) == 1 and _lines_at(a1, x=1.0) == 1  # comfort = 1
    assert _lines_at(a1, y=1.0) == 1 and _lines_at(a2, y=1.0) == 1  # force = 1
    assert _lines_at(a0, y=1.0) == 0 and _lines_at(a2, x=1.0) == 0
    assert all(ax.get_legend() is None for ax in fig.axes) and len(fig.legends) == 1
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert labels == ["infeasible", "feasible", "Pareto front", "Table 5 CM", "Table 5 ADM",
                      "limit (= 1)"]
    # handling spans less than a decade: its minor ticks are labelled, as plain numbers
    minor = [t.get_text() for t in a0.yaxis.get_minorticklabels() if t.get_text()]
    assert minor and all("e" not in t and "$" not in t for t in minor)
    assert {"0.05", "0.2"} <= set(minor)


def _spectrum(dx: float = 0.04) -> tuple[RoadParams, RoadSpectrum]:
    road = RoadParams(gd_n0=16.6e-6)
    n = np.linspace(0, 0.5 / dx, 4000)
    return road, RoadSpectrum(n=n, measured=road.sampled_psd(n, dx), target=road.spatial_psd(n),
                              sampled=road.sampled_psd(n, dx), spacing=dx, length=2e4)


def test_road_psd_letters_sit_inside_their_bands_away_from_the_road(figures, tmp_path: Path
                                                                     ) -> None:
    road, spectrum = _spectrum()
    plots.road_psd_figure(spectrum, ISO8608_CLASSES, tmp_path / "r.png", title="road")
    (fig,) = figures
    (ax,) = fig.axes
    letters = {t.get_text(): t.get_position() for t in ax.texts if t.get_text() in
               ISO8608_CLASSES}
    assert set(letters) >= {"A", "B", "C", "D"}
    for name, (x, y) in letters.items():
        c = ISO8608_CLASSES[name]
        lower, upper = (c.lower * (x / 0.1) ** -2, c.upper * (x / 0.1) ** -2)
        assert lower < y < upper, name  # between its own boundaries
        assert not 1 / 3 < y / float(road.spatial_psd(x)) < 3, name
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[2].startswith("exact spectrum of its samples (every 0.04 m)")
    assert ax.get_xlim()[1] > spectrum.nyquist  # the fold up to Nyquist is in view
    assert _lines_at(ax, x=spectrum.nyquist) == 1


def test_time_histories_show_suspension_travel(figures, tmp_path: Path) -> None:
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.compute.simulate import simulate

    plant = prepare("paper")
    runs = {label: simulate(plant, make_design(plant, m), duration=2.0, settle=1.0,
                            rng=np.random.default_rng(0))
            for label, m in (("passive", "passive"), ("Table 5 ADM", "adm"))}
    from halfcar_tune.output.report import TIME_HISTORY_VARIABLES

    plots.time_history_figure(runs, TIME_HISTORY_VARIABLES, tmp_path / "t.png", title="t",
                              window=1.0)
    (fig,) = figures
    ylabels = [ax.get_ylabel() for ax in fig.axes if ax.get_visible()]
    assert "front suspension travel [m]" in ylabels and "rear suspension travel [m]" in ylabels
    assert len(ylabels) == 10 and len(fig.legends) == 1


def test_frequency_response_shows_every_design_given(figures, tmp_path: Path) -> None:
    f = np.geomspace(0.1, 50, 50)
    one = {"xp1_acc": np.ones(50, complex), "xp2_acc": np.ones(50, complex)}
    plots.frequency_response_figure(f, {"passive": one, "Table 5 ADM": one, "best": one},
                                    tmp_path / "f.png", title="f")
    (fig,) = figures
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["passive", "Table 5 ADM", "best"]
    assert [ln.get_linestyle() for ln in fig.axes[0].get_lines()] == [":", "-", "--"]


def test_wk_comfort_axis_is_labelled_wk_and_has_no_limit_line(figures, tmp_path: Path) -> None:
    """Issue 17 item 13: on the Wk comfort measure feasibility is the raw acceleration
    limit, which is no line on the Wk axis: the axis says Wk and draws no comfort = 1."""
    labels, lines = plots.objective_axes("wk")
    assert labels["comfort"] == "comfort: Wk-weighted acc x90 / limit [-]"
    assert "comfort" not in lines and lines["force"] == 1.0
    raw_labels, raw_lines = plots.objective_axes("raw")
    assert raw_labels["comfort"] == "comfort: acc x90 / limit [-]"
    assert raw_lines == {"comfort": 1.0, "force": 1.0}
    trials, front = _trials()
    plots.pareto_figure(trials, front, {"Table 5 CM": (1.107, 0.033, 0.32)},
                        tmp_path / "p.png", title="t", comfort="wk")
    (fig,) = figures
    a0, a1, a2 = fig.axes
    assert _lines_at(a0, x=1.0) == 0 and _lines_at(a1, x=1.0) == 0  # no comfort = 1
    assert _lines_at(a1, y=1.0) == 1 and _lines_at(a2, y=1.0) == 1  # force = 1 stays
    assert a0.get_xlabel() == "comfort: Wk-weighted acc x90 / limit [-]"


def test_time_histories_draw_the_saturation_and_limit_lines(figures, tmp_path: Path) -> None:
    from halfcar_tune.compute.evaluate import make_design, prepare
    from halfcar_tune.compute.nonlinear import simulate_nonlinear
    from halfcar_tune.model.events import RoadEvent, event_profile

    plant = prepare("paper")
    prof = event_profile(RoadEvent("step"), wheelbase=plant.car.params.wheelbase, speed=20.0,
                         dt=5e-4, tail=2.0)
    run = simulate_nonlinear(plant, make_design(plant, "adm").K, prof, record_every=4)
    fmax = run.hardware.max_force
    assert fmax == (500.0, 500.0)
    plots.time_history_figure({"Table 5 ADM": run}, ["xp1_acc", "f1", "f2"], tmp_path / "e.png",
                              title="e", window=3.0, saturation={"f1": fmax[0], "f2": fmax[1]},
                              limits={"xp1_acc": 0.2})
    (fig,) = figures
    axes = [ax for ax in fig.axes if ax.get_visible()]

    def levels(ax, gid: str) -> list[float]:
        out = []
        for ln in ax.get_lines():
            if ln.get_gid() == gid:
                y = np.asarray(ln.get_ydata(), dtype=float)
                assert y[0] == y[-1] and ln.get_linestyle() in ("--", "-.")
                out.append(float(y[0]))
        return sorted(out)

    assert levels(axes[0], "limit") == [-0.2, 0.2] and levels(axes[0], "saturation") == []
    for ax, m in zip(axes[1:], fmax, strict=True):
        assert levels(ax, "saturation") == [-m, m] and levels(ax, "limit") == []
        (force,) = [ln for ln in ax.get_lines() if ln.get_gid() is None]
        # the exerted force reaches the line after the step and never passes it
        y = np.abs(np.asarray(force.get_ydata(), dtype=float))
        assert y.max() == pytest.approx(m, rel=1e-9)
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert legend == ["Table 5 ADM"]  # the lines are explained in the caption, not the key
