"""A report as typed blocks, rendered to Markdown and to a self-contained HTML page.

Text in a block is always text: the Markdown renderer escapes what Markdown would read as
markup and the HTML renderer escapes everything, so a study name, a scenario description or a
stored study attribute cannot add a heading, a link or an image. An :class:`Image` is the
only way a file reaches the page, and the HTML renderer inlines only the files the caller says
it wrote. Neither renderer parses Markdown.
"""

from __future__ import annotations

import base64
import html
import re
import unicodedata
from collections.abc import Collection, Sequence
from dataclasses import dataclass
from pathlib import Path

from halfcar_tune.output.baseline_report import pipe_table

__all__ = [
    "Block",
    "BulletList",
    "Code",
    "Heading",
    "Image",
    "Paragraph",
    "Span",
    "Table",
    "Text",
    "markdown_text",
    "plain",
    "render_html",
    "render_markdown",
]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
STYLE = ("body{font-family:sans-serif;max-width:1400px;margin:2em auto;padding:0 1em}"
         "table{border-collapse:collapse;font-size:12px}td,th{border:1px solid #ccc;"
         "padding:3px 6px;text-align:right}td.fail{background:#fdd}img{max-width:100%}"
         ".text{text-align:left}code{overflow-wrap:anywhere}")
"""The page's style sheet (a cell ending in FAIL has the class ``fail``, one of a text column
the class ``text``)."""


@dataclass(frozen=True)
class Text:
    """Literal text (any characters; never markup)."""

    text: str


@dataclass(frozen=True)
class Code:
    """Literal text shown as code (a name, a file, a command).

    In Markdown it is a code span only when it holds nothing but letters, digits, spaces and
    ``_.,:;/+=@%^()-``; otherwise it is escaped text, as :class:`Text`.
    """

    text: str


Span = Text | Code


@dataclass(frozen=True)
class Heading:
    """A heading of ``level`` 1 (the title) to 6."""

    level: int
    spans: tuple[Span, ...]

    def __post_init__(self) -> None:
        if not 1 <= self.level <= 6:
            raise ValueError(f"heading level must be 1 to 6, got {self.level}")


@dataclass(frozen=True)
class Paragraph:
    """A paragraph of spans."""

    spans: tuple[Span, ...]


@dataclass(frozen=True)
class BulletList:
    """An unordered list; each item a sequence of spans."""

    items: tuple[tuple[Span, ...], ...]


@dataclass(frozen=True)
class Table:
    """A table of literal cells; the first row is the header."""

    rows: tuple[tuple[str, ...], ...]
    left: tuple[int, ...] = ()
    """Columns of text, left-aligned in HTML (the others, numbers, are right-aligned)."""

    def __post_init__(self) -> None:
        if not self.rows or len({len(r) for r in self.rows}) != 1:
            raise ValueError("a table needs a header and rows of its width")


_SPACE = re.compile(r"\s+")  # Unicode white space: line and paragraph separators too
_FILE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*\.png")


@dataclass(frozen=True)
class Image:
    """A PNG the report wrote, by its path; shown by its bare file name in Markdown and as a
    data URI in HTML.

    The file name must be plain (letters, digits, ``_.-``, ending in ``.png``); the HTML
    renderer further refuses any file not among those it is told were written.
    """

    file: Path
    alt: str

    def __post_init__(self) -> None:
        if not _FILE_NAME.fullmatch(self.file.name):
            raise ValueError(f"not a plain PNG file name: {self.file.name!r}")


Block = Heading | Paragraph | BulletList | Table | Image


def plain(text: str) -> str:
    """``text`` on one line: every run of white space (newlines included) one space, other
    control characters U+FFFD."""
    one_line = _SPACE.sub(" ", text)
    return "".join("\ufffd" if unicodedata.category(c) == "Cc" else c for c in one_line)


# ----------------------------------------------------------------------------- Markdown
_ALWAYS = frozenset("\\`*[]<>!|~&$")
"""Characters escaped wherever they are: emphasis, code, links and images, raw HTML, table
cells, strike-through, entities, maths."""
_CODE_SAFE = re.compile(r"[A-Za-z0-9 _.,:;/+=@%^()-]*")
"""Text shown as a code span as it is; anything else becomes escaped text."""


def markdown_text(text: str) -> str:
    """``text`` (made :func:`plain`) escaped so that Markdown shows it literally.

    Backslash-escaped: ``\\ ` * [ ] < > ! | ~ & $`` everywhere; ``_`` unless it joins two
    letters or digits (``xp1_acc``); ``#`` at the start or after a space. Parentheses need no
    escape once brackets are escaped. What only matters at the start of a line (``-``, ``+``,
    ``1.``) is handled by the block renderer.
    """
    s = plain(text)
    out = []
    for i, c in enumerate(s):
        before = s[i - 1] if i else " "
        after = s[i + 1] if i + 1 < len(s) else " "
        if (c in _ALWAYS
                or (c == "_" and not (before.isalnum() and after.isalnum()))
                or (c == "#" and before == " ")):
            out.append("\\" + c)
        else:
            out.append(c)
    return "".join(out)


def _md_span(span: Span) -> str:
    text = plain(span.text).strip(" ")
    if isinstance(span, Code) and text and _CODE_SAFE.fullmatch(text):
        return f"`{text}`"
    return markdown_text(span.text)


_LINE_START = re.compile(r"[-+=](?!\d)|\d+[.)](?= |$)")


def _md_line(spans: Sequence[Span]) -> str:
    """Spans on one line; a start that Markdown would read as a list marker, a setext
    underline or a thematic break is escaped."""
    line = "".join(_md_span(s) for s in spans).strip(" ")
    m = _LINE_START.match(line)
    return line[: m.end() - 1] + "\\" + line[m.end() - 1:] if m else line


def _md_block(block: Block) -> str:
    if isinstance(block, Heading):
        return "#" * block.level + " " + _md_line(block.spans)
    if isinstance(block, Paragraph):
        return _md_line(block.spans)
    if isinstance(block, BulletList):
        return "\n".join("- " + _md_line(item) for item in block.items)
    if isinstance(block, Table):
        return pipe_table([[markdown_text(c) for c in r] for r in block.rows])
    return f"![{markdown_text(block.alt)}]({block.file.name})"


def render_markdown(blocks: Sequence[Block]) -> str:
    """The blocks as Markdown (CommonMark with pipe tables), separated by blank lines."""
    return "\n\n".join(_md_block(b) for b in blocks) + "\n"


# ----------------------------------------------------------------------------- HTML
def _esc(text: str) -> str:
    return html.escape(plain(text), quote=True)


def _html_spans(spans: Sequence[Span]) -> str:
    return "".join(f"<code>{_esc(s.text)}</code>" if isinstance(s, Code) else _esc(s.text)
                   for s in spans)


def _html_image(image: Image, written: Collection[Path]) -> str:
    if image.file not in written:
        raise ValueError(f"{image.file} was not written by this report: not inlined")
    data = image.file.read_bytes()
    if not data.startswith(PNG_SIGNATURE):
        raise ValueError(f"{image.file} is not a PNG file")
    return (f'<figure><img alt="{_esc(image.alt)}" '
            f'src="data:image/png;base64,{base64.b64encode(data).decode("ascii")}"></figure>')


def _html_block(block: Block, written: Collection[Path]) -> str:
    if isinstance(block, Heading):
        return f"<h{block.level}>{_html_spans(block.spans)}</h{block.level}>"
    if isinstance(block, Paragraph):
        return f"<p>{_html_spans(block.spans)}</p>"
    if isinstance(block, BulletList):
        return "<ul>" + "".join(f"<li>{_html_spans(i)}</li>" for i in block.items) + "</ul>"
    if isinstance(block, Table):
        head = "".join(f'<th class="text">{_esc(c)}</th>' if i in block.left
                       else f"<th>{_esc(c)}</th>" for i, c in enumerate(block.rows[0]))
        def cell(i: int, c: str) -> str:
            cls = " ".join(k for k, on in (("fail", plain(c).endswith("FAIL")),
                                           ("text", i in block.left)) if on)
            return f'<td class="{cls}">{_esc(c)}</td>' if cls else f"<td>{_esc(c)}</td>"

        body = "".join("<tr>" + "".join(cell(i, c) for i, c in enumerate(r)) + "</tr>"
                       for r in block.rows[1:])
        return f"<table><tr>{head}</tr>{body}</table>"
    return _html_image(block, written)


def render_html(blocks: Sequence[Block], *, title: str, written: Collection[Path]) -> str:
    """The blocks as one self-contained HTML page, images inlined as PNG data URIs.

    Parameters
    ----------
    blocks : sequence of Block
        The document.
    title : str
        The page title (literal text).
    written : collection of Path
        The files the caller wrote; an :class:`Image` of any other file is refused.

    Raises
    ------
    ValueError
        An image is not among ``written`` or is not a PNG (a bug of the caller).
    """
    body = "".join(_html_block(b, written) for b in blocks)
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_esc(title)}</title>"
            f"<style>{STYLE}</style></head><body>{body}</body></html>")
