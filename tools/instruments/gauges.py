"""The four instruments: the paper's artificial horizon and altimeter, and the heading and vertical speed
indicators a PX4 user expects beside them. Each draws from a PanelState (tools.instruments.panel)."""

from __future__ import annotations

import math

from mavfleet.tools.instruments.svg import Canvas, Instrument, polar

SKY, GROUND, AMBER = "#2a7fd4", "#8a5a2b", "#f5b400"
PX_PER_DEG = 2.0  # the horizon's pitch ladder: 10 deg is 20 px


def finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class ArtificialHorizon(Instrument):
    """Roll and pitch: the sky/ground ball turns by the roll (the horizon line's right end rises when the
    vehicle rolls right) and moves down by the pitch; a pitch ladder every 5 deg, a roll scale on top."""

    name, flag = "horizon", "ATT"

    def valid(self, s) -> bool:
        return finite(s.roll_rad, s.pitch_rad)

    def draw(self, c: Canvas, s) -> None:
        roll, pitch = math.degrees(s.roll_rad), math.degrees(s.pitch_rad)
        with (
            c.clip_circle(100, 100, 92),
            c.group(rotate=-roll, translate=(0.0, pitch * PX_PER_DEG), cls="attitude-ball"),
        ):
            c.reuse("horizon-ball", _ball)
        c.reuse("horizon-roll-scale", _roll_scale)
        with c.group(rotate=-roll):  # the roll pointer rides the ball's turn
            c.polygon([(100, 12), (94, 24), (106, 24)], fill=AMBER, cls="roll-pointer")
        c.reuse("horizon-aircraft", _aircraft)


def _ball(c: Canvas) -> None:
    """The sky, the ground, the horizon line and the pitch ladder (every 5 deg, labelled every 10), level."""
    c.rect(-200, -400, 600, 500, fill=SKY)
    c.rect(-200, 100, 600, 500, fill=GROUND)
    c.line(-200, 100, 400, 100, stroke="white", width=2, cls="horizon-line")
    for deg in range(-30, 35, 5):
        if deg:
            half = 22 if deg % 10 == 0 else 11
            y = 100 - deg * PX_PER_DEG
            c.line(100 - half, y, 100 + half, y, stroke="white", width=1.5, cls="pitch-ladder")
            if deg % 10 == 0:
                c.text(100 + half + 12, y, str(abs(deg)), size=10)


def _roll_scale(c: Canvas) -> None:
    c.tick_scale(100, 100, 92, -60, 60, (-60, -45, -30, -20, -10, 0, 10, 20, 30, 45, 60), angle=float, length=7,
                 major=30)  # fmt: skip


def _aircraft(c: Canvas) -> None:
    """The fixed aircraft symbol: two wings and the centre dot."""
    c.polygon([(55, 100), (85, 100), (92, 108), (85, 104), (55, 104)], fill=AMBER)
    c.polygon([(145, 100), (115, 100), (108, 108), (115, 104), (145, 104)], fill=AMBER)
    c.circle(100, 100, 3, fill=AMBER)


class Altimeter(Instrument):
    """Altitude AMSL: the long hand turns once per 100 m, the short once per 1000 m; the drum reads it to
    0.1 m, the relative altitude below; the Kollsman window shows the altimeter setting (hPa)."""

    name, flag = "altimeter", "ALT"

    def valid(self, s) -> bool:
        return finite(s.alt_amsl_m)

    def draw_face(self, c: Canvas) -> None:
        super().draw_face(c)
        c.tick_scale(100, 100, 94, 0, 360, [v * 2.0 for v in range(50)], angle=lambda v: v * 3.6, length=5,
                     major=10.0, label=lambda v: str(int(v // 10)))  # fmt: skip
        c.text(100, 56, "m x10", size=9, fill="#aaa")

    def draw(self, c: Canvas, s) -> None:
        alt = s.alt_amsl_m
        hundreds, thousands = (alt % 100.0) * 3.6, (alt % 1000.0) * 0.36
        x, y = polar(100, 100, 50, thousands)
        c.line(100, 100, x, y, stroke="white", width=6, cls="alt-hand-1000")
        x, y = polar(100, 100, 82, hundreds)
        c.line(100, 100, x, y, stroke="white", width=3, cls="alt-hand-100")
        c.circle(100, 100, 5, fill="#ddd")
        c.rect(62, 128, 76, 24, fill="#000", stroke="#888")  # the drum and the windows over the hands
        c.text(100, 140, f"{alt:.1f}", size=15, cls="alt-readout")
        c.rect(64, 68, 72, 16, fill="#000")
        rel = f"REL {s.alt_rel_m:+.1f}" if finite(s.alt_rel_m) else "REL ---"
        c.text(100, 76, rel, size=10, fill="#ccc", cls="alt-relative")
        c.rect(128, 92, 44, 16, fill="#000", stroke="#888")
        c.text(150, 100, f"{s.baro_hpa:.1f}", size=9, cls="kollsman")


class HeadingIndicator(Instrument):
    """Heading: the compass card turns under a fixed lubber line; the readout in degrees true."""

    name, flag = "heading", "HDG"

    def valid(self, s) -> bool:
        return finite(s.heading_deg)

    @staticmethod
    def _card(c: Canvas) -> None:
        c.tick_scale(100, 100, 92, 0, 360, range(0, 360, 5), angle=float, length=6, major=30, label=_card_label)

    def draw(self, c: Canvas, s) -> None:
        with c.group(rotate=-s.heading_deg, cls="compass-card"):
            c.reuse("compass-card", self._card)
        c.polygon([(100, 6), (94, 20), (106, 20)], fill=AMBER, cls="lubber-line")
        c.polygon([(100, 70), (92, 120), (100, 112), (108, 120)], fill=AMBER)
        c.text(100, 140, f"{round(s.heading_deg) % 360:03d}", size=15, cls="heading-readout")


class VerticalSpeedIndicator(Instrument):
    """Climb (m/s): the needle from 9 o'clock, up for a climb, over +-5 m/s (pinned beyond); the readout."""

    name, flag = "vsi", "VS"
    FULL_M_S = 5.0

    def valid(self, s) -> bool:
        return finite(s.climb_m_s)

    def draw_face(self, c: Canvas) -> None:
        super().draw_face(c)
        c.tick_scale(100, 100, 92, 120, 420, [v * 0.5 for v in range(-10, 11)],
                     angle=lambda v: 270 + v / self.FULL_M_S * 150, length=6, major=1.0,
                     label=lambda v: f"{abs(v):g}")  # fmt: skip
        c.text(130, 100, "m/s", size=9, fill="#aaa")

    def draw(self, c: Canvas, s) -> None:
        v = max(-self.FULL_M_S, min(self.FULL_M_S, s.climb_m_s))
        x, y = polar(100, 100, 80, 270 + v / self.FULL_M_S * 150)
        c.line(100, 100, x, y, stroke="white", width=4, cls="vsi-needle")
        c.circle(100, 100, 5, fill="#ddd")
        c.text(100, 140, f"{s.climb_m_s:+.1f}", size=14, cls="vsi-readout")


def _card_label(deg: float) -> str:
    return {0: "N", 90: "E", 180: "S", 270: "W"}.get(int(deg), str(int(deg) // 10))


INSTRUMENTS = (ArtificialHorizon(), Altimeter(), HeadingIndicator(), VerticalSpeedIndicator())
