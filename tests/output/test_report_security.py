"""The report under hostile input: user text is never markup, only the report's own images are
inlined, a study without a complete trial and a full disk are one-line errors."""

from __future__ import annotations

import base64
import os
import re
import resource
import signal
import subprocess
import sys
from pathlib import Path

import optuna
import pandas as pd
import pytest
from optuna.trial import TrialState
from PIL import Image as PILImage

from halfcar_tune.errors import OutputError, StudyError
from halfcar_tune.model.scenario import bundled_scenario, load_scenario
from halfcar_tune.output.document import (
    BulletList,
    Code,
    Heading,
    Image,
    Paragraph,
    Table,
    Text,
    render_html,
    render_markdown,
)
from halfcar_tune.output.files import write_atomic
from halfcar_tune.output.report import build_report
from halfcar_tune.study.engine.search import tune
from halfcar_tune.study.problem.config import SearchConfig
from halfcar_tune.study.store.opening import load_existing_study

ROOT = Path(__file__).resolve().parents[2]
EVIL = "![x](/etc/passwd)"
PASSWD = Path("/etc/passwd").read_bytes()
PNGS = {"pareto.png", "history.png", "hypervolume.png", "importance.png", "time_histories.png",
        "event.png", "disk_margin.png", "road_psd.png",
        "frequency_response.png"}


def cli(*args: str, **kw) -> subprocess.CompletedProcess[str]:
    """The command line in a subprocess running this checkout's package."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)}
    return subprocess.run([sys.executable, "-m", "halfcar_tune.cli", *args],
                          capture_output=True, text=True, cwd=ROOT, env=env, timeout=600,
                          **kw)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    root = tmp_path_factory.mktemp("hostile")
    return root, f"sqlite:///{root / 's.db'}"


def assert_only_own_images(out: Path) -> tuple[str, str]:
    """report.html inlines exactly the PNGs the report wrote and nothing of /etc/passwd;
    report.md references only those PNGs. Return both documents."""
    page = (out / "report.html").read_text(encoding="utf-8")
    md = (out / "report.md").read_text(encoding="utf-8")
    assert base64.b64encode(PASSWD[:30]).decode() not in page  # /etc/passwd, base64
    assert base64.b64encode(PASSWD).decode() not in page
    assert "root:" not in page and "root:" not in md
    srcs = re.findall(r"""src\s*=\s*["']?([^"'\s>]*)""", page, flags=re.IGNORECASE)
    assert len(srcs) == page.lower().count("src=") == len(PNGS)
    assert all(s.startswith("data:image/png;base64,") for s in srcs)
    inlined = sorted(base64.b64decode(s.split(",", 1)[1]) for s in srcs)
    assert inlined == sorted((out / p).read_bytes() for p in PNGS)
    assert page.lower().count("<img") == len(PNGS)
    # Markdown: every unescaped image reference is one of the report's PNGs
    refs = re.findall(r"(?<!\\)!\[[^\]]*\]\(([^)]*)\)", md)
    assert sorted(refs) == sorted(PNGS)
    assert not any(ln.lstrip().startswith("!") for ln in md.splitlines()
                   if "/etc/passwd" in ln)
    return md, page


def test_study_name_is_text_not_markup(store: tuple[Path, str]) -> None:
    root, url = store
    name = "n\n![x](/etc/passwd)\n<b>&"
    study = tune(21, storage=url, study_name=name).study
    out = root / "r-name"
    build_report(study, out)
    md, page = assert_only_own_images(out)
    # one heading line: the newline of the name does not start a Markdown block
    assert md.splitlines()[0] == r"# Study n \!\[x\](/etc/passwd) \<b\>\&"
    assert "<h1>Study <code>n ![x](/etc/passwd) &lt;b&gt;&amp;</code></h1>" in page
    assert "<title>n ![x](/etc/passwd) &lt;b&gt;&amp;</title>" in page
    assert "<b>" not in page


def test_scenario_description_is_text_not_markup(store: tuple[Path, str]) -> None:
    root, url = store
    toml = bundled_scenario("paper").read_text(encoding="utf-8")
    toml = re.sub(r'(?m)^description = .*$',
                  'description = """evil\n\n![x](/etc/passwd) | *a* `b` _c_ # d"""', toml)
    toml = toml.replace('name = "paper"', 'name = "hostile"')
    path = root / "hostile.toml"
    path.write_text(toml, encoding="utf-8")
    assert load_scenario(path).description == "evil\n\n![x](/etc/passwd) | *a* `b` _c_ # d"
    study = tune(21, path, storage=url, study_name="described").study
    assert study.user_attrs["scenario_source"] == str(path)
    out = root / "r-desc"
    build_report(study, out)
    md, page = assert_only_own_images(out)
    line = next(ln for ln in md.splitlines() if ln.startswith("- Scenario"))
    assert line == r"- Scenario `hostile`: evil \!\[x\](/etc/passwd) \| \*a\* \`b\` \_c\_ \# d"
    assert ("<li>Scenario <code>hostile</code>: evil ![x](/etc/passwd) | *a* `b` _c_ # d</li>"
            in page)


def test_study_attribute_is_text_not_markup(store: tuple[Path, str]) -> None:
    """``comfort`` is one stored attribute that reaches the report's text unchecked
    (``method`` must name a design method, ``mode`` decides how trials are read)."""
    root, url = store
    study = tune(21, storage=url, study_name="attr").study
    study.set_user_attr("comfort", "raw\n![x](/etc/passwd)")
    out = root / "r-attr"
    build_report(optuna.load_study(study_name="attr", storage=url), out)
    md, page = assert_only_own_images(out)
    assert r"comfort measure raw \!\[x\](/etc/passwd);" in md
    assert "comfort measure raw ![x](/etc/passwd);" in page


def test_plot_titles_are_text_not_mathtext(tmp_path: Path) -> None:
    """A study name with ``$...$`` that is no valid TeX does not crash the plots."""
    from halfcar_tune.output.plots import history_figure

    trials = pd.DataFrame({"number": [0, 1, 2], "state": ["COMPLETE"] * 3,
                           "comfort": [1.0, 0.5, 0.7], "feasible": [True, False, True]})
    path = history_figure(trials, ["comfort"], tmp_path / "h.png",
                          title=r"s$\nocommand{x}$ and $x_$: optimisation history")
    with PILImage.open(path) as img:
        assert img.size == (1100, 286)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["h.png"]


# ----------------------------------------------------------------------------- the blocks
def test_markdown_escapes_what_would_be_markup() -> None:
    md = render_markdown([
        Heading(1, (Text("Study "), Code("plain-name.v2"))),
        Heading(2, (Text("Study "), Code("a`b #"))),
        Paragraph((Text("- not\r\na list\u2028# nor a heading"),)),
        Paragraph((Text("1. no list; 2.5 mm, xp1_acc and _x_ <a> &amp; $y$ ~z~ | end #"),)),
        BulletList(((Text("+ item"),), (Text("x"),))),
        Table((("h", "unit"), ("xp1_acc", "m/s^2"), ("a|b", "-"))),
    ])
    assert md.splitlines() == [
        "# Study `plain-name.v2`", "",
        r"## Study a\`b \#", "",
        r"\- not a list \# nor a heading", "",
        r"1\. no list; 2.5 mm, xp1_acc and \_x\_ \<a\> \&amp; \$y\$ \~z\~ \| end \#", "",
        r"- \+ item", "- x", "",
        "| h | unit |", "|---|---|", "| xp1_acc | m/s^2 |", r"| a\|b | - |",
    ]


def test_html_escapes_and_inlines_only_written_pngs(tmp_path: Path) -> None:
    png = tmp_path / "p.png"
    png.write_bytes(b"\x89PNG\r\n\x1a\n" + b"0" * 10)
    page = render_html([Paragraph((Text('<script>alert("x")</script>'),)),
                        Table((("a", "b"), ("1 FAIL", "2 pass"))), Image(png, 'a"b')],
                       title="<t>", written={png})
    assert "<script>" not in page and "&lt;script&gt;alert(&quot;x&quot;)" in page
    assert '<tr><td class="fail">1 FAIL</td><td>2 pass</td></tr>' in page
    data = base64.b64encode(png.read_bytes()).decode()
    assert f'alt="a&quot;b" src="data:image/png;base64,{data}"' in page
    assert "<title>&lt;t&gt;</title>" in page
    with pytest.raises(ValueError, match="was not written by this report"):
        render_html([Image(tmp_path / "q.png", "q")], title="t", written={png})
    fake = tmp_path / "passwd.png"
    fake.write_bytes(PASSWD)
    with pytest.raises(ValueError, match="is not a PNG"):
        render_html([Image(fake, "x")], title="t", written={fake})
    with pytest.raises(ValueError, match="not a plain PNG file name"):
        Image(Path("/etc/passwd"), "x")


# -------------------------------------------------------------------- no complete trial
def _study_without_complete_trial(url: str, name: str) -> None:
    attrs = SearchConfig(scenario=load_scenario("paper"), study_name=name).study_attrs()
    study = optuna.create_study(storage=url, study_name=name, directions=["minimize"] * 3)
    for k, v in attrs.items():
        study.set_user_attr(k, v)
    study.add_trial(optuna.trial.create_trial(state=TrialState.FAIL))


def test_study_without_complete_trial_is_one_line(tmp_path: Path) -> None:
    url = f"sqlite:///{tmp_path / 's.db'}"
    _study_without_complete_trial(url, "empty")
    out = tmp_path / "o"
    r = cli("report", "--study-name", "empty", "--storage", url, "--out", str(out))
    assert r.returncode == 2, r.stderr
    assert r.stderr == ("halfcar-tune: error: study 'empty' has no complete trial: nothing "
                        "to report\n")
    assert r.stdout == ""
    assert not out.exists()
    # the API says the same, before it creates anything
    with pytest.raises(StudyError, match="study 'empty' has no complete trial"):
        build_report(load_existing_study("empty", url), tmp_path / "api")
    assert not (tmp_path / "api").exists()


# -------------------------------------------------------------------------- a full disk
WRITTEN = ["trials.csv", "trials.units.csv", "pareto.csv", "pareto.units.csv", "gains.csv",
           "gains.units.csv", "pareto.png", "history.png", "hypervolume.png", "importance.png",
           "time_histories.png", "event.png", "disk_margin.png", "road_psd.png",
           "frequency_response.png",
           "report.md",
           "report.html"]
"""The files of a report in the order it writes them."""


def _limit_file_size(limit: int) -> None:
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # writes beyond the limit fail with EFBIG


@pytest.mark.parametrize(("limit", "failed"), [
    # the CSVs (under 10 kB) and SQLite's shared-memory file (32 KiB, made when the CLI
    # opens the study) fit, the first PNG (about 50 kB) does not
    (40_000, "pareto.png"),
    # every PNG fits (the largest, the time histories, about 0.7 MB), the page (1.5 MB,
    # the PNGs inlined) does not
    (1_000_000, "report.html"),
])
@pytest.mark.slow
def test_full_disk_is_one_line_and_leaves_no_partial_file(
        store: tuple[Path, str], tmp_path: Path, limit: int, failed: str) -> None:
    _, url = store
    tune(21, storage=url, study_name="full")  # made once, then already complete
    out = tmp_path / "o"
    r = cli("report", "--study-name", "full", "--storage", url, "--out", str(out),
            preexec_fn=lambda: _limit_file_size(limit))
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1, r.stderr
    assert r.stderr == f"halfcar-tune: error: cannot write {out / failed}: File too large\n"
    # the files written before it are whole; no truncated file, no temporary file
    before = WRITTEN[:WRITTEN.index(failed)]
    assert sorted(p.name for p in out.iterdir()) == sorted(before)
    assert len(pd.read_csv(out / "trials.csv")) == 21
    for name in before:
        if name.endswith(".png"):
            with PILImage.open(out / name) as img:
                img.load()  # a truncated PNG raises here
    if "report.md" in before:
        assert (out / "report.md").read_text().endswith("(column, unit, description).\n")
    # the study is intact
    assert len(load_existing_study("full", url).trials) == 21


def test_write_atomic_leaves_the_old_file_or_the_new_one(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "a.txt"
    assert write_atomic(path, lambda tmp: tmp.write_text("old")) == path
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~_umask())

    def broken(tmp: Path) -> None:
        tmp.write_text("half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OutputError, match=r"^cannot write .*a\.txt: No space left on device$"):
        write_atomic(path, broken)
    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, lambda tmp: (_ for _ in ()).throw(KeyboardInterrupt))
    assert path.read_text() == "old"
    assert [p.name for p in path.parent.iterdir()] == ["a.txt"]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
