"""Lines of styled runs, and a frame of them that rich draws as ready segments.

The dashboard shares the loop's interpreter, so every millisecond it draws is one the loop may
wait for the GIL: the view is drawn as lines of styled runs (boxes included) handed to rich as
ready segments, not as nested tables and panels that rich would measure and lay out again on
every frame (17 ms a frame that way, about 2 ms this way).
"""

from __future__ import annotations

from rich.console import Console, ConsoleOptions, RenderResult
from rich.segment import Segment
from rich.style import Style

_STYLES: dict[str, Style | None] = {"": None}


def _style(name: str) -> Style | None:
    style = _STYLES.get(name, False)
    if style is False:
        style = _STYLES[name] = Style.parse(name)
    return style


class Line:
    """One line of the view: runs of ``(text, style)``, every character one cell wide.

    A much smaller thing than :class:`rich.text.Text`: no wrapping, no spans to merge, no
    measuring. The view is made of these and handed to rich as ready segments (:class:`Frame`).
    """

    __slots__ = ("parts",)

    def __init__(self, text: str = "", style: str = ""):
        self.parts: list[tuple[str, str]] = [(text, style)] if text else []

    @classmethod
    def assemble(cls, *parts: Line | str | tuple[str, str]) -> Line:
        line = cls()
        for part in parts:
            if isinstance(part, Line):
                line.parts.extend(part.parts)
            elif isinstance(part, tuple):
                line.append(*part)
            else:
                line.append(part)
        return line

    def append(self, text: str, style: str | None = "") -> None:
        if text:
            self.parts.append((text, style or ""))

    def append_text(self, other: Line) -> None:
        self.parts.extend(other.parts)

    @property
    def cell_len(self) -> int:
        return sum(len(text) for text, _ in self.parts)

    @property
    def plain(self) -> str:
        return "".join(text for text, _ in self.parts)

    def copy(self) -> Line:
        line = Line()
        line.parts = list(self.parts)
        return line

    def truncate(self, width: int, *, overflow: str = "crop", pad: bool = False) -> None:
        """Cut to ``width`` cells (an ellipsis shows the cut), or pad with spaces."""
        out: list[tuple[str, str]] = []
        used = 0
        cut = False
        for text, style in self.parts:
            if used + len(text) <= width:
                out.append((text, style))
                used += len(text)
                continue
            cut = True
            if width - used > 0:
                out.append((text[: width - used], style))
                used = width
            break
        if cut and overflow == "ellipsis" and out:
            text, style = out[-1]
            out[-1] = (text[:-1] + "…", style)
        if pad and used < width:
            out.append((" " * (width - used), ""))
        self.parts = out


class Frame:
    """The whole view, rendered by rich as segments, cropped to the console's width."""

    def __init__(self, lines: list[Line]):
        self.lines = lines

    @property
    def plain(self) -> str:
        return "\n".join(line.plain for line in self.lines)

    def __rich_console__(self, console: Console, options: ConsoleOptions) -> RenderResult:
        width = options.max_width
        new_line = Segment.line()
        for line in self.lines:
            if line.cell_len > width:
                line = line.copy()
                line.truncate(width)
            for text, style in line.parts:
                yield Segment(text, _style(style))
            yield new_line


def styled_line(chars: list[str], styles: list[str]) -> Line:
    """One line from per-cell characters and styles, as runs of equal style."""
    line = Line()
    start = 0
    for x in range(1, len(chars) + 1):
        if x == len(chars) or styles[x] != styles[start]:
            line.append("".join(chars[start:x]), style=styles[start] or None)
            start = x
    return line


def box(title: str, lines: list[Line], width: int, style: str, *, pad: int = 1) -> list[Line]:
    """``lines`` inside a rounded box ``width`` cells wide, with ``title`` in the top edge."""
    inner = width - 2 - 2 * pad
    title = f" {title} "[: max(0, width - 4)]
    top = Line.assemble(("╭─", style), (title, style), ("─" * (width - 3 - len(title)) + "╮",
                                                          style))
    out = [top]
    space = " " * pad
    for line in lines:
        body = line.copy()
        body.truncate(inner, overflow="ellipsis", pad=True)
        out.append(Line.assemble(("│", style), space, body, space, ("│", style)))
    out.append(Line("╰" + "─" * (width - 2) + "╯", style=style))
    return out


def side_by_side(left: list[Line], right: list[Line], left_w: int, gap: int = 1) -> list[Line]:
    """``left`` (padded to ``left_w`` cells) and ``right`` beside it, line by line."""
    out = []
    for i in range(max(len(left), len(right))):
        line = left[i].copy() if i < len(left) else Line(" " * left_w)
        line.truncate(left_w, pad=True)
        line.append(" " * gap)
        if i < len(right):
            line.append_text(right[i])
        out.append(line)
    return out

