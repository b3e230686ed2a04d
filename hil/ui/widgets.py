"""The cockpit's drawing: a braille canvas, line plots, the map, and gauge text.

Drawn with Textual's own ``Static`` and Rich text (no plotting library): a braille cell holds
2 x 4 dots, so an 80-column terminal gives 160 dots across, and a redraw is a few hundred
microseconds of pure Python (the plots redraw at 5 Hz).  Colours are Okabe-Ito (safe for the
common colour-vision deficiencies), and every series is also named in its legend, so nothing is
told by colour alone.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from rich.console import Console
from rich.segment import Segment
from rich.style import Style
from rich.text import Text
from textual.geometry import Region
from textual.strip import Strip
from textual.widget import Widget

from hil.ui.state import CockpitState, fmt_value

# Okabe-Ito
ORANGE, SKY, GREEN, YELLOW, BLUE, VERMILLION, PURPLE, GREY = (
    "#E69F00", "#56B4E9", "#009E73", "#F0E442", "#0072B2", "#D55E00", "#CC79A7", "#999999")
MEASURED, SMO, STO, DESIRED, ACTUAL = YELLOW, SKY, ORANGE, PURPLE, SKY

_BITS = ((0x01, 0x08), (0x02, 0x10), (0x04, 0x20), (0x40, 0x80))
_BITS_NP = np.array(_BITS, dtype=np.uint8)


Run = tuple[str, "str | Style | None"]  # (text, style) of a stretch of one line
Line = tuple[Run, ...]


class BrailleCanvas:
    """``w`` x ``h`` cells of braille dots (2 x 4 each); the last colour drawn in a cell wins."""

    def __init__(self, w: int, h: int) -> None:
        self.w, self.h = max(1, w), max(1, h)
        self.px, self.py = self.w * 2, self.h * 4  # the size in dots
        self.dots = [0] * (self.w * self.h)
        self.colour: list[str | None] = [None] * (self.w * self.h)
        self.chars: dict[int, tuple[str, str]] = {}  # cell -> (character, style) drawn over the dots

    def copy(self) -> BrailleCanvas:
        """An independent canvas with the same drawing (a cached layer to draw on)."""
        cv = BrailleCanvas.__new__(BrailleCanvas)
        cv.w, cv.h, cv.px, cv.py = self.w, self.h, self.px, self.py
        cv.dots, cv.colour, cv.chars = self.dots[:], self.colour[:], dict(self.chars)
        return cv

    def dot(self, x: float, y: float, colour: str) -> None:
        """A dot at pixel (x, y); y grows downwards; outside is ignored."""
        xi, yi = int(x), int(y)
        if 0 <= xi < self.px and 0 <= yi < self.py:
            i = (yi >> 2) * self.w + (xi >> 1)
            self.dots[i] |= _BITS[yi & 3][xi & 1]
            self.colour[i] = colour

    def line(self, x0: float, y0: float, x1: float, y1: float, colour: str) -> None:
        """Dots at ``n + 1`` evenly spaced points from (x0, y0) to (x1, y1), ``n`` the longer side."""
        dx, dy = x1 - x0, y1 - y0
        n = int(max(abs(dx), abs(dy))) + 1
        px, py, w, dots, col = self.px, self.py, self.w, self.dots, self.colour
        if n > 4 * (px + py):  # far outside: clip by sampling only the visible range
            n = 4 * (px + py)
        for k in range(n + 1):
            f = k / n
            xi, yi = int(x0 + dx * f), int(y0 + dy * f)
            if 0 <= xi < px and 0 <= yi < py:
                i = (yi >> 2) * w + (xi >> 1)
                dots[i] |= _BITS[yi & 3][xi & 1]
                col[i] = colour

    def dots_at(self, xi: np.ndarray, yi: np.ndarray, colour: str) -> None:
        """Dots at the integer pixels (``xi``, ``yi``), all one colour; outside is ignored."""
        inside = (xi >= 0) & (xi < self.px) & (yi >= 0) & (yi < self.py)
        xi, yi = xi[inside], yi[inside]
        if not len(xi):
            return
        acc = np.zeros(self.w * self.h, dtype=np.uint8)
        np.bitwise_or.at(acc, (yi >> 2) * self.w + (xi >> 1), _BITS_NP[yi & 3, xi & 1])
        cells = np.flatnonzero(acc)
        dots, col = self.dots, self.colour
        for i, b in zip(cells.tolist(), acc[cells].tolist()):
            dots[i] |= b
            col[i] = colour

    def char(self, x: float, y: float, ch: str, style: str) -> None:
        xi, yi = int(x) >> 1, int(y) >> 2
        if 0 <= xi < self.w and 0 <= yi < self.h and x >= 0 and y >= 0:
            self.chars[yi * self.w + xi] = (ch, style)

    def lines(self, style: str = "") -> list[Line]:
        """Each row as runs of one style (``style`` under every cell, as a Rich ``Text``'s own style).

        Only the cells with dots or a character are visited (found with numpy), the blanks between
        them go in as one run each: a wide map or plot is mostly blank, and visiting every cell in
        Python was most of the UI's time on a big terminal."""
        pre = style + " " if style else ""
        w, chars, dots, colour = self.w, self.chars, self.dots, self.colour
        marked = np.flatnonzero(np.fromiter(dots, dtype=np.uint8, count=len(dots))).tolist()
        if chars:
            marked = sorted(set(marked).union(chars))
        by_row: dict[int, list[int]] = {}
        for i in marked:
            by_row.setdefault(i // w, []).append(i)
        blank: Line = ((" " * w, style or ""),)
        out: list[Line] = []
        for r in range(self.h):
            cells = by_row.get(r)
            if cells is None:
                out.append(blank)
                continue
            runs: list[Run] = []
            text: list[str] = []
            cur: str | None = None
            col, base = 0, r * w
            for i in cells:
                c = i - base
                if c > col:  # the blank cells before this one
                    if cur != style:
                        if text:
                            runs.append(("".join(text), cur or ""))
                        text, cur = [], style
                    text.append(" " * (c - col))
                if i in chars:
                    ch, st = chars[i]
                    st = pre + st if st else style
                else:
                    ch = chr(0x2800 + dots[i])
                    k = colour[i]
                    st = pre + k if k else style
                if st != cur:
                    if text:
                        runs.append(("".join(text), cur or ""))
                    text, cur = [ch], st
                else:
                    text.append(ch)
                col = c + 1
            if col < w:
                if cur != style:
                    if text:
                        runs.append(("".join(text), cur or ""))
                    text, cur = [], style
                text.append(" " * (w - col))
            if text:
                runs.append(("".join(text), cur or ""))
            out.append(tuple(runs))
        return out


class StripView(Widget):
    """A widget drawn from lines of ``(text, style)`` runs through Textual's line API.

    ``show(lines)`` repaints only the lines that differ from those shown, and never asks for a
    layout (the size comes from the stylesheet); a line's strip is built when it is next painted.
    The styles are laid over the widget's own (its colours and background), as a ``Static`` would.
    """

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self._lines: list[Line] = []
        self._strips: list[Strip | None] = []
        self._base: Style | None = None
        self._pad = Style()
        self._width = -1
        self._styles: dict[str | Style | None, Style] = {}  # a run's style (text, Style or None) -> the Style drawn
        self.repaints = 0  # how many times show() changed what is drawn

    def show(self, lines: list[Line]) -> bool:
        """Draw ``lines`` (cropped to the width); False if they are what is drawn already."""
        old = self._lines
        if lines == old:
            return False
        self._lines = lines
        self.repaints += 1
        width = self.size.width
        if len(lines) != len(old) or width != self._width:
            self._strips = [None] * len(lines)
            self.refresh()
            return True
        changed = [i for i, (a, b) in enumerate(zip(lines, old)) if a != b]
        for i in changed:
            self._strips[i] = None
        regions, start = [], changed[0]
        for i, j in zip(changed, changed[1:] + [-1]):
            if j != i + 1:  # the end of a run of changed lines
                regions.append(Region(0, start, width, i + 1 - start))
                start = j
        self.refresh(*regions)
        return True

    def render_line(self, y: int) -> Strip:
        base = self.visual_style.rich_style
        width = self.size.width
        if base != self._base or width != self._width or len(self._strips) != len(self._lines):
            self._base, self._width, self._styles = base, width, {}
            self._pad = Style(bgcolor=base.bgcolor)  # past the text: the background only, as a Static
            self._strips = [None] * len(self._lines)
        if not 0 <= y < len(self._lines):
            return Strip.blank(width, base)
        strip = self._strips[y]
        if strip is None:
            strip = self._strips[y] = self._strip(self._lines[y], base, width)
        return strip

    def _strip(self, line: Line, base: Style, width: int) -> Strip:
        styles = self._styles
        segs = []
        for text, style in line:
            st = styles.get(style)
            if st is None:
                st = styles[style] = (base + (Style.parse(style) if isinstance(style, str) else style)) if style \
                    else base
            segs.append(Segment(text, st))
        return Strip(segs).crop_extend(0, width, self._pad)


class TextView(StripView):
    """A panel showing a Rich ``Text``, as a ``Static`` would but repainting only the lines that
    changed.  A line longer than the panel is cropped, or ends in ``…`` when the text's overflow
    is ``"ellipsis"`` (the text's own ``no_wrap`` wish: nothing wraps)."""

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self._text: Text | None = None
        self._text_key: tuple[Any, Text] | None = None
        self._text_width = -1

    def show_text(self, text: Text) -> bool:
        """Show ``text``; False if it is what is shown already."""
        key = (text.style, text)
        if key == self._text_key:
            return False
        self._text, self._text_key = text, key
        self._text_width = width = self.size.width
        return self.show(text_lines(text, width, self.app.console))

    def render_line(self, y: int) -> Strip:
        width = self.size.width
        if self._text is not None and width != self._text_width:  # resized: cut the lines anew
            self._text_width = width
            self._lines = text_lines(self._text, width, self.app.console)
        return super().render_line(y)


def text_lines(text: Text, width: int, console: Console) -> list[Line]:
    """``text``'s lines as runs, each cut to ``width`` cells (Rich's crop or ellipsis)."""
    out: list[Line] = []
    for line in text.split("\n", allow_blank=True):
        if line.cell_len > width:
            line.truncate(max(0, width), overflow=text.overflow or "crop")
        if line.spans:
            out.append(tuple((seg.text, seg.style) for seg in line.render(console) if seg.text))
        else:  # Text.render leaves the text's own style out when there are no spans
            out.append(((line.plain, console.get_style(line.style)),) if line.plain else ())
    return out


def _blank_body(n: int, mid: int) -> list[Line]:
    """``n`` empty lines with ``--`` on line ``mid`` (nothing to draw yet)."""
    return [(("--", "dim"),) if i == mid else () for i in range(n)]


def _nice_range(lo: float, hi: float) -> tuple[float, float]:
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return -1.0, 1.0
    if hi - lo < 1e-9:
        pad = max(abs(hi) * 0.05, 0.5)
        return lo - pad, hi + pad
    pad = (hi - lo) * 0.05
    return lo - pad, hi + pad


def _fmt_axis(v: float) -> str:
    a = abs(v)
    if a >= 1e4:
        return f"{v:.3g}"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    return f"{v:.2f}"


class LinePlot(StripView):
    """Series of ``CockpitState.series`` against core time, over the last ``span_s`` seconds."""

    DEFAULT_CSS = "LinePlot { height: 1fr; min-height: 5; }"

    def __init__(self, title: str, series: Sequence[tuple[str, str, str]], *, unit: str = "",
                 scale: float = 1.0, span_s: float = 60.0, wrap_deg: bool = False, offset: str | None = None,
                 id: str | None = None) -> None:
        super().__init__(id=id)
        self.title, self.series_spec, self.unit = title, list(series), unit
        self.scale, self.span_s, self.wrap_deg = scale, span_s, wrap_deg
        self.from_origin = offset  # "x" / "y": drawn from ``CockpitState.plot_origin`` (the title says which)

    def draw(self, state: CockpitState) -> bool:
        """Redraw from ``state``; False if too small or nothing changed on screen."""
        w, h = self.content_size.width, self.content_size.height
        if w < 12 or h < 3:
            return False
        return self.show(self.plot_lines(state, w, h))

    def plot_lines(self, state: CockpitState, w: int, h: int) -> list[Line]:
        """The plot at ``w`` x ``h`` cells: a legend line with each series' value now (the latest
        sample's, ``--`` for a gap, as the Overview), then the canvas with the axis range on the left."""
        age = state.snapshot_age()
        head: list[Run] = [(self.title, "bold")]
        ref = 0.0
        origin = state.plot_origin() if self.from_origin in ("x", "y") else None
        if origin is not None:
            ref = origin[0][0 if self.from_origin == "x" else 1]
            head.append((f" [{self.unit or '-'} from {origin[1]}]", "dim"))
        elif self.unit:
            head.append((f" [{self.unit}]", "dim"))
        data = []
        t_end = None
        for key, _, _ in self.series_spec:
            s = state.series.get(key)
            if s is not None and len(s):
                t_end = s.t[-1] if t_end is None else max(t_end, s.t[-1])
        scale, wrap = self.scale, self.wrap_deg
        for key, label, colour in self.series_spec:
            s = state.series.get(key)
            ts, vs = s.window(t_end, self.span_s) if (s is not None and t_end is not None) else ([], [])
            t = np.array(ts, dtype=float)
            v = np.array(vs, dtype=float)  # None (a gap) -> NaN
            if scale != 1.0:
                v = v * scale
            if ref:
                v = v - ref
            if wrap:
                v = np.remainder(v + 180.0, 360.0) - 180.0  # Python's % on floats, elementwise
            data.append((t, v, colour))
            # The value now, as the Overview shows it: the latest sample (a gap, e.g. no desired
            # speed in Recovery, is `--`), not the last one that had a value.
            last = float(v[-1]) if len(v) and not np.isnan(v[-1]) else None
            head += [("  ", ""), (f"{label} ", colour), (fmt_value(last, ".2f", age), "")]
        axis = h >= 6  # a time axis row under the canvas when there is room, else the span in the title
        if not axis:
            head.insert(2 if len(head) > 1 and head[1][1] == "dim" else 1, (f" last {self.span_s:g} s", "dim"))
        lines: list[Line] = [tuple(head)]
        body_h = h - 1 - (1 if axis else 0)
        plot_w = w - 8
        finite = [v[~np.isnan(v)] for _, v, _ in data]
        finite = [f for f in finite if len(f)]
        if not finite or t_end is None or body_h < 1:
            return lines + _blank_body(body_h, body_h // 2)
        lo, hi = _nice_range(min(float(f.min()) for f in finite), max(float(f.max()) for f in finite))
        cv = BrailleCanvas(plot_w, body_h)
        t0 = t_end - self.span_s
        sx = (cv.px - 1) / self.span_s
        sy = (cv.py - 1) / (hi - lo)
        if lo < 0 < hi:  # the zero line, dotted
            y0 = (hi - 0.0) * sy
            for x in range(0, cv.px, 4):
                cv.dot(x, y0, GREY)
        for t, v, colour in data:
            _trace(cv, (t - t0) * sx, (hi - v) * sy, colour, cv.px / 4, cv.py / 2 if wrap else None)
        rows = cv.lines("dim")
        for i, row in enumerate(rows):
            label = _fmt_axis(hi) if i == 0 else _fmt_axis(lo) if i == len(rows) - 1 else ""
            lines.append(((f"{label:>7} ", "dim"),) + row)
        if axis:
            lines.append(((" " * 8 + _time_axis(self.span_s, plot_w, t_end), "dim"),))
        return lines


def _time_axis(span_s: float, width: int, t_end: float) -> str:
    """The plot's time axis, ``width`` cells: the window's start, middle and end in seconds before
    the latest sample (``-60s`` ... ``-30s`` ... ``0s t=123.4``)."""
    cells = [" "] * width
    right = f"0s t={t_end:.1f}"
    if len(right) > width // 3:
        right = "0s"
    marks = [(0, f"-{span_s:g}s"), ((width - 1) // 2, f"-{span_s / 2:g}s"), (width - len(right), right)]
    end = 0
    for pos, text in marks:
        pos = max(pos, end)
        if pos + len(text) > width:
            break
        cells[pos:pos + len(text)] = list(text)
        end = pos + len(text) + 1
    return "".join(cells)


def _trace(cv: BrailleCanvas, xs: np.ndarray, ys: np.ndarray, colour: str, near_x: float,
           jump_y: float | None) -> None:
    """A series' samples at pixels (``xs``, ``ys``; NaN is a gap) as a polyline on ``cv``: each
    sample joined by a line to the one before when it is less than ``near_x`` away across and
    (with ``jump_y``, for a wrapped angle) at most ``jump_y`` up or down, else a lone dot.

    The dots are those of ``BrailleCanvas.dot`` and ``.line`` for every sample, found with numpy:
    one series is one colour and dots only add, so the order does not matter; the lines between
    consecutive samples in one column of dots together fill that column from their lowest to
    their highest dot, and the lines that cross to another column are sampled as ``line`` does."""
    n = len(xs)
    if n == 0:
        return
    valid = ~np.isnan(ys)
    xs0, ys0 = np.where(valid, xs, 0.0), np.where(valid, ys, 0.0)
    xi, yi = xs0.astype(np.int64), ys0.astype(np.int64)  # int(): truncation, as BrailleCanvas.dot
    joined = np.zeros(n, dtype=bool)
    joined[1:] = valid[1:] & valid[:-1] & (np.abs(np.diff(xs0)) < near_x)
    if jump_y is not None:
        joined[1:] &= ~(np.abs(np.diff(ys0)) > jump_y)
    same_col = np.zeros(n, dtype=bool)
    same_col[1:] = joined[1:] & (xi[1:] == xi[:-1])
    parts_x, parts_y = [], []
    lone = valid & ~joined  # a dot each
    parts_x.append(xi[lone])
    parts_y.append(yi[lone])
    cross = np.flatnonzero(joined & ~same_col)  # a line each, from the sample before
    if len(cross):
        x0, y0 = xs0[cross - 1], ys0[cross - 1]
        dx, dy = xs0[cross] - x0, ys0[cross] - y0
        steps = np.minimum(np.maximum(np.abs(dx), np.abs(dy)).astype(np.int64) + 1, 4 * (cv.px + cv.py))
        line = np.repeat(np.arange(len(cross)), steps + 1)
        k = np.arange(len(line)) - np.repeat(np.cumsum(steps + 1) - (steps + 1), steps + 1)
        f = k / steps[line]
        parts_x.append((x0[line] + dx[line] * f).astype(np.int64))
        parts_y.append((y0[line] + dy[line] * f).astype(np.int64))
    starts = np.flatnonzero(~same_col)  # a column run: a sample and the ones after it in its column
    multi = np.diff(np.append(starts, n)) > 1
    if multi.any():
        lo = np.maximum(np.minimum.reduceat(yi, starts)[multi], 0)
        hi = np.minimum(np.maximum.reduceat(yi, starts)[multi], cv.py - 1)
        cols = xi[starts[multi]]
        size = np.maximum(hi - lo + 1, 0)
        parts_x.append(np.repeat(cols, size))
        parts_y.append(np.repeat(lo, size) + np.arange(int(size.sum())) - np.repeat(np.cumsum(size) - size, size))
    cv.dots_at(np.concatenate(parts_x), np.concatenate(parts_y), colour)


class MapView(StripView):
    """The mission (waypoints, legs, the planned path, acceptance circles), the track, and the boat.

    The mission's layer (geofence, legs, acceptance circles) is drawn once per mission, size and
    view, and the track and the boat on a copy of it at each redraw."""

    DEFAULT_CSS = "MapView { height: 1fr; }"

    def __init__(self, *, id: str | None = None) -> None:
        super().__init__(id=id)
        self._layer: BrailleCanvas | None = None
        self._layer_key: tuple[Any, ...] | None = None
        self._layer_mission: dict[str, Any] | None = None
        self.layer_draws = 0

    def draw(self, state: CockpitState) -> bool:
        """Redraw from ``state``; False if too small or nothing changed on screen."""
        w, h = self.content_size.width, self.content_size.height
        if w < 10 or h < 4:
            return False
        return self.show(self.map_lines(state, w, h))

    def map_lines(self, state: CockpitState, w: int, h: int) -> list[Line]:
        """The map at ``w`` x ``h`` cells: a legend line, the canvas, a scale bar in the last row."""
        wps = [tuple(p) for p in (state.mission.get("waypoints") or [])]
        track = state.track
        est = _boat_pose(state)
        recent = itertools.islice(track, max(0, len(track) - 400), None)
        planned = state.mission.get("planned_path") or []
        pts = [(x, y) for x, y, *_ in wps] + [(p[0], p[1]) for p in planned] + list(recent) + ([est[:2]] if est else [])
        head: list[Run] = [("Map", "bold"), ("  wpt ", "bold dim"), ("o", f"bold {ORANGE}"),
                           ("  track ", "bold dim"), ("⠿", f"bold {SKY}"), ("  boat ", "bold dim"),
                           ("@", f"bold {YELLOW}")]
        if planned:
            head += [("  path ", "bold dim"), ("⠶", f"bold {GREEN}")]
        seg = state.get("guidance", "segment")
        if seg is not None:
            head.append((f"  leg {seg}", "bold dim"))
        if not pts:
            return [tuple(head)] + _blank_body(h - 1, h // 2)
        xs, ys = [p[0] for p in pts], [p[1] for p in pts]
        r_max = max((p[2] for p in wps if len(p) > 2), default=0.0)
        x0, x1 = min(xs) - r_max, max(xs) + r_max
        y0, y1 = min(ys) - r_max, max(ys) + r_max
        span = max(x1 - x0, y1 - y0, 10.0) * 1.08
        cpx, cpy = w * 2, (h - 1) * 4
        # braille dots are about square (a cell is 1:2, 2 x 4 dots): one scale for both axes
        scale = min((cpx - 1) / span, (cpy - 1) / span * 1.0)
        cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
        hx, hy = cpx / 2, cpy / 2

        def to_px(x: float, y: float) -> tuple[float, float]:
            return (hx + (x - cx) * scale, hy - (y - cy) * scale)

        key = (w, h, scale, cx, cy)
        if self._layer is None or key != self._layer_key or state.mission is not self._layer_mission:
            self._layer = self._mission_layer(state.mission, wps, w, h - 1, scale, to_px)
            self._layer_key, self._layer_mission = key, state.mission
        cv = self._layer.copy()
        prev = None
        last = None  # the dot the last line ended in; a point in that same dot draws nothing new
        for p in track:
            q = to_px(*p)
            if prev is not None:
                cell = (int(q[0]), int(q[1]))
                if cell == last and cell == (int(prev[0]), int(prev[1])):
                    prev = q
                    continue
                cv.line(prev[0], prev[1], q[0], q[1], SKY)
                last = (int(prev[0] + (q[0] - prev[0])), int(prev[1] + (q[1] - prev[1])))
            prev = q
        for i, wp in enumerate(wps):
            px, py = to_px(wp[0], wp[1])
            cv.char(px, py, "o" if i else "H", f"bold {ORANGE}")
        if est is not None:
            bx, by = to_px(est[0], est[1])
            if est[2] is not None:
                L = max(6.0, min(cv.px, cv.py) / 6)
                cv.line(bx, by, bx + L * math.cos(est[2]), by - L * math.sin(est[2]), YELLOW)
            cv.char(bx, by, "@", f"bold {YELLOW}")
        scale_m = _nice_scale(span / 4)
        foot = f"{scale_m:g} m = {scale_m * scale / 2:.0f} cols"
        rows = cv.lines()
        if len(rows) > 1:
            rows[-1] = ((foot[:w], "dim"),)
        return [tuple(head)] + rows

    def _mission_layer(self, mission: dict[str, Any], wps: list[tuple[float, ...]], w: int, h: int, scale: float,
                       to_px: Any) -> BrailleCanvas:
        """The geofence, the legs, the planned path and the acceptance circles on an empty canvas."""
        self.layer_draws += 1
        cv = BrailleCanvas(w, h)
        for poly in _polygons(mission.get("geofence")):
            ring = [to_px(v[0], v[1]) for v in poly] + [to_px(poly[0][0], poly[0][1])]
            for a, b in zip(ring, ring[1:]):
                cv.line(a[0], a[1], b[0], b[1], VERMILLION)
        for a, b in zip(wps, wps[1:]):
            pa, pb = to_px(a[0], a[1]), to_px(b[0], b[1])
            cv.line(pa[0], pa[1], pb[0], pb[1], GREY)
        planned = mission.get("planned_path") or []
        for a, b in zip(planned, planned[1:]):  # the path the guidance follows (supervisor.path_planner)
            pa, pb = to_px(a[0], a[1]), to_px(b[0], b[1])
            cv.line(pa[0], pa[1], pb[0], pb[1], GREEN)
        for wp in wps:
            if len(wp) > 2 and wp[2] > 0:
                r = wp[2] * scale
                n = max(12, int(r * 6))
                px, py = to_px(wp[0], wp[1])
                for k in range(n):
                    a = 2 * math.pi * k / n
                    cv.dot(px + r * math.cos(a), py + r * math.sin(a), ORANGE)
        return cv


def _polygons(gf: object) -> list[list[list[float]]]:
    """The geofence's polygons: a list of [x, y] vertices, or a list of {"vertices": [...]}."""
    if not isinstance(gf, list) or not gf:
        return []
    if all(isinstance(p, dict) for p in gf):
        return [p["vertices"] for p in gf if isinstance(p.get("vertices"), list) and len(p["vertices"]) >= 3]
    if all(isinstance(v, (list, tuple)) and len(v) >= 2 for v in gf) and len(gf) >= 3:
        return [gf]
    return []


def _nice_scale(x: float) -> float:
    if x <= 0:
        return 1.0
    e = 10 ** math.floor(math.log10(x))
    for m in (1, 2, 5, 10):
        if m * e >= x:
            return m * e
    return 10 * e


def _boat_pose(state: CockpitState) -> tuple[float, float, float | None] | None:
    ests = state.get("estimates") or {}
    e = ests.get("smo") or next(iter(ests.values()), None)
    if e and e.get("x") is not None and e.get("y") is not None:
        psi = e.get("psi") if state.get("heading_known") is not False else None
        return e["x"], e["y"], psi
    m = state.get("measured") or {}
    if m.get("x") is not None and m.get("y") is not None:
        return m["x"], m["y"], m.get("psi")
    return None


def gauge(value: float | None, lo: float, hi: float, width: int, env: tuple[float, float] | None = None,
          setpoint: float | None = None, stale: str | None = None) -> Text:
    """A horizontal scale ``lo..hi``: ``[`` ``]`` the envelope, ``|`` zero, ``^`` the setpoint,
    ``#`` the value (``<``/``>`` when off the scale)."""
    width = max(5, width)
    cells = ["-"] * width

    def pos(v: float) -> int:
        return int(round((v - lo) / (hi - lo) * (width - 1)))

    if lo < 0 < hi:
        cells[pos(0.0)] = "|"
    if env is not None:
        for v, ch in ((env[0], "["), (env[1], "]")):
            if lo <= v <= hi:
                cells[pos(v)] = ch
    styles = ["dim"] * width
    if setpoint is not None and lo <= setpoint <= hi:
        cells[pos(setpoint)] = "^"
        styles[pos(setpoint)] = f"bold {PURPLE}"
    if value is not None and stale is None:
        if value < lo:
            cells[0], styles[0] = "<", f"bold {VERMILLION}"
        elif value > hi:
            cells[-1], styles[-1] = ">", f"bold {VERMILLION}"
        else:
            p = pos(value)
            out_env = env is not None and not env[0] <= value <= env[1]
            cells[p], styles[p] = "#", f"bold {VERMILLION if out_env else SKY}"
    t = Text(no_wrap=True, overflow="crop")
    for ch, st in zip(cells, styles):
        t.append(ch, st)
    return t
