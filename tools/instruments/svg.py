"""The instruments' drawing primitives and base class, rendering to SVG (the paper's avionics library, section 2).

    class Clock(Instrument):
        name, flag = "clock", "CLK"
        def valid(self, s): return math.isfinite(s.time_s)
        def draw(self, c, s):
            c.circle(100, 100, 90, fill="#222")
            c.tick_scale(100, 100, 88, 0, 360, range(0, 60, 5), length=8)
            with c.group(rotate=s.time_s * 6): c.line(100, 100, 100, 20, stroke="white", width=3)

An instrument draws on a 200 x 200 canvas (x right, y down, centre 100, 100); angles on dials are
degrees clockwise from 12 o'clock, as on a compass card. When its data are invalid (a field NaN
or out of range, or stale) it draws its face and a red flag instead of its needles, as real
avionics do: never a needle at a wrong value.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterable, Iterator
from html import escape


def _f(x: float) -> str:
    return f"{x:.2f}".rstrip("0").rstrip(".")


class Canvas:
    """SVG elements appended in drawing order; groups and clip regions nest."""

    _reused: dict[str, list[str]] = {}  # drawings that never change (a dial's scale), by name

    def __init__(self, size: int = 200, uid: str = "i") -> None:
        """uid: unique among the SVGs of one page (the ids of clip regions derive from it)."""
        self.size = size
        self.uid = uid
        self.parts: list[str] = []
        self._defs: list[str] = []
        self._clips = 0

    def _add(self, tag: str, cls: str | None, **attrs) -> None:
        if cls:
            attrs["class"] = cls
        text = " ".join(f'{k.replace("_", "-")}="{_f(v) if isinstance(v, float) else escape(str(v))}"'
                        for k, v in attrs.items() if v is not None)  # fmt: skip
        self.parts.append(f"<{tag} {text}/>")

    def line(self, x1: float, y1: float, x2: float, y2: float, stroke: str = "white", width: float = 2.0,
             cls: str | None = None) -> None:  # fmt: skip
        self._add("line", cls, x1=float(x1), y1=float(y1), x2=float(x2), y2=float(y2), stroke=stroke,
                  stroke_width=float(width))  # fmt: skip

    def rect(self, x: float, y: float, w: float, h: float, fill: str, stroke: str | None = None,
             cls: str | None = None) -> None:  # fmt: skip
        self._add("rect", cls, x=float(x), y=float(y), width=float(w), height=float(h), fill=fill, stroke=stroke)

    def circle(self, cx: float, cy: float, r: float, fill: str = "none", stroke: str | None = None,
               width: float = 2.0, cls: str | None = None) -> None:  # fmt: skip
        self._add("circle", cls, cx=float(cx), cy=float(cy), r=float(r), fill=fill, stroke=stroke,
                  stroke_width=float(width))  # fmt: skip

    def polygon(self, points: Iterable[tuple[float, float]], fill: str, stroke: str | None = None,
                cls: str | None = None) -> None:  # fmt: skip
        self._add("polygon", cls, points=" ".join(f"{_f(x)},{_f(y)}" for x, y in points), fill=fill, stroke=stroke)

    def arc(self, cx: float, cy: float, r: float, start_deg: float, end_deg: float, stroke: str = "white",
            width: float = 2.0, cls: str | None = None) -> None:  # fmt: skip
        """An arc of radius r from start_deg to end_deg, clockwise from 12 o'clock."""
        (x1, y1), (x2, y2) = polar(cx, cy, r, start_deg), polar(cx, cy, r, end_deg)
        large = 1 if (end_deg - start_deg) % 360 > 180 else 0
        d = f"M {_f(x1)} {_f(y1)} A {_f(r)} {_f(r)} 0 {large} 1 {_f(x2)} {_f(y2)}"
        self._add("path", cls, d=d, fill="none", stroke=stroke, stroke_width=float(width))

    def text(self, x: float, y: float, s: str, size: float = 14.0, fill: str = "white", anchor: str = "middle",
             cls: str | None = None, weight: str | None = None) -> None:  # fmt: skip
        attrs = {"x": _f(x), "y": _f(y), "font-size": _f(size), "fill": fill, "text-anchor": anchor,
                 "font-family": "DejaVu Sans Mono, monospace", "dominant-baseline": "middle"}  # fmt: skip
        if weight:
            attrs["font-weight"] = weight
        if cls:
            attrs["class"] = cls
        head = " ".join(f'{k}="{escape(v)}"' for k, v in attrs.items())
        self.parts.append(f"<text {head}>{escape(s)}</text>")

    def tick_scale(self, cx: float, cy: float, r: float, start_deg: float, end_deg: float, values: Iterable[float],
                   angle: Callable[[float], float] | None = None, length: float = 8.0, major: float | None = None,
                   label: Callable[[float], str] | None = None, stroke: str = "white") -> None:  # fmt: skip
        """Ticks inward from radius r at each value; `angle(value)` places it (default: values spread linearly
        over start..end); every `major` value gets a longer tick and its `label`."""
        values = list(values)
        lo, hi = (values[0], values[-1]) if values else (0.0, 1.0)
        place = angle or (lambda v: start_deg + (v - lo) / ((hi - lo) or 1.0) * (end_deg - start_deg))
        for v in values:
            a = place(v)
            is_major = major is not None and abs(v / major - round(v / major)) < 1e-9
            inner = r - (length * 1.8 if is_major else length)
            (x1, y1), (x2, y2) = polar(cx, cy, r, a), polar(cx, cy, inner, a)
            self.line(x1, y1, x2, y2, stroke=stroke, width=2.0 if is_major else 1.0)
            if is_major and label is not None:
                tx, ty = polar(cx, cy, inner - 10, a)
                self.text(tx, ty, label(v), size=12)

    def reuse(self, key: str, draw: Callable[[Canvas], None]) -> None:
        """draw(canvas) once (it must not depend on the data nor clip), then its elements again from memory."""
        parts = Canvas._reused.get(key)
        if parts is None:
            scratch = Canvas(self.size)
            draw(scratch)
            parts = Canvas._reused[key] = scratch.parts
        self.parts.extend(parts)

    @contextlib.contextmanager
    def group(self, rotate: float = 0.0, about: tuple[float, float] = (100.0, 100.0), translate=(0.0, 0.0),
              cls: str | None = None) -> Iterator[None]:  # fmt: skip
        """Elements drawn inside turn by `rotate` degrees clockwise about `about`, after moving by `translate`."""
        (ax, ay), (tx, ty) = about, translate
        transform = f"rotate({_f(rotate)} {_f(ax)} {_f(ay)}) translate({_f(tx)} {_f(ty)})"
        self.parts.append(f'<g transform="{transform}"' + (f' class="{cls}"' if cls else "") + ">")
        yield
        self.parts.append("</g>")

    @contextlib.contextmanager
    def clip_circle(self, cx: float, cy: float, r: float) -> Iterator[None]:
        """Elements drawn inside show only within the circle (a dial's window)."""
        self._clips += 1
        cid = f"{self.uid}-clip{self._clips}"
        self._defs.append(f'<clipPath id="{cid}"><circle cx="{_f(cx)}" cy="{_f(cy)}" r="{_f(r)}"/></clipPath>')
        self.parts.append(f'<g clip-path="url(#{cid})">')
        yield
        self.parts.append("</g>")

    def svg(self, cls: str) -> str:
        defs = f"<defs>{''.join(self._defs)}</defs>" if self._defs else ""
        return (f'<svg xmlns="http://www.w3.org/2000/svg" class="{cls}" viewBox="0 0 {self.size} {self.size}" '
                f'width="{self.size}" height="{self.size}">{defs}{"".join(self.parts)}</svg>')  # fmt: skip


def polar(cx: float, cy: float, r: float, deg: float) -> tuple[float, float]:
    """The point at radius r and deg clockwise from 12 o'clock (screen coordinates, y down)."""
    a = math.radians(deg)
    return cx + r * math.sin(a), cy - r * math.cos(a)


class Instrument:
    """One instrument: draws itself from a PanelState (tools.instruments.panel) on a Canvas."""

    name = "instrument"  # its CSS class, and the slot it fills on the page
    flag = "FAIL"  # the word its invalid flag shows

    def valid(self, state) -> bool:
        raise NotImplementedError

    def face(self, c: Canvas) -> None:
        """What does not move (the bezel, the scales), drawn with and without data; from memory after the first."""
        c.reuse(f"face:{self.name}", self.draw_face)

    def draw_face(self, c: Canvas) -> None:
        c.circle(100, 100, 98, fill="#111", stroke="#555", width=3)

    def draw(self, c: Canvas, state) -> None:
        raise NotImplementedError

    def render(self, state, uid: str = "") -> str:
        """The instrument as an SVG element; uid makes its internal ids unique on a page of many."""
        c = Canvas(uid=uid or self.name)
        self.face(c)
        if self.valid(state):
            self.draw(c, state)
        else:
            self.invalid_flag(c)
        return c.svg(f"instrument {self.name}")

    def invalid_flag(self, c: Canvas) -> None:
        """A red flag across the dial with the instrument's word (what avionics show on lost or bad data)."""
        c.line(40, 40, 160, 160, stroke="#e22", width=6, cls="invalid-cross")
        c.line(160, 40, 40, 160, stroke="#e22", width=6, cls="invalid-cross")
        c.rect(60, 86, 80, 28, fill="#e22", cls="invalid-flag")
        c.text(100, 101, self.flag, size=18, fill="white", weight="bold", cls="invalid-flag-text")
