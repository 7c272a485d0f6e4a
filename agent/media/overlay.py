"""The text drawn into frames: captions, gesture labels, alerts and the time stamp.

`Overlay.draw(frame, t)` darkens a box behind each text and writes it with DejaVu (from the
system or matplotlib's wheel, else Pillow's own font; never fetched). Captions group the words
into phrases (a new one after a pause or a sentence end) and show the newest two lines, the
word just said highlighted; a gesture label flashes at its stroke in videos and is named a
little before it on contact sheets. `overlay_bands` gives the rows the overlay may use at the
top and bottom of a frame; everything between them is the robot's.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass

import numpy as np

from agent.media.timeline import Timeline

GESTURE_LEAD_S = 0.6  # contact sheets also name a gesture this long before its stroke
FLASH_S = 0.25  # the label is drawn highlighted this long from the stroke
PHRASE_GAP_S = 1.0  # a pause this long between word starts begins a new caption
CAPTION_HOLD_S = 1.6  # a caption stays this long after its last word starts
ALERT_HOLD_S = 2.5


_FONT_FILES = {
    True: ("/usr/share/fonts/truetype/dejavu/DejaVuSans-Bold.ttf", "DejaVuSans-Bold.ttf"),
    False: ("/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf", "DejaVuSans.ttf"),
}


@functools.lru_cache(maxsize=32)
def load_font(size: int, bold: bool = False):
    """DejaVu from the system or from matplotlib's wheel, else Pillow's own font; never fetched."""
    from PIL import ImageFont

    system, bundled = _FONT_FILES[bold]
    candidates = [system]
    try:
        from importlib import resources

        candidates.append(
            str(resources.files("matplotlib") / "mpl-data" / "fonts" / "ttf" / bundled)
        )
    except ModuleNotFoundError:
        pass
    for path in candidates:
        if os.path.isfile(path):
            return ImageFont.truetype(path, size)
    return ImageFont.load_default(size=size)


@dataclass(frozen=True)
class _Phrase:
    start: float
    end: float
    words: tuple[tuple[float, str], ...]


def _phrases(words: list[tuple[float, str]]) -> list[_Phrase]:
    """Words grouped into captions: a new one after a pause or a sentence end."""
    groups: list[list[tuple[float, str]]] = []
    for t, w in sorted(words):
        if (
            not groups
            or t - groups[-1][-1][0] > PHRASE_GAP_S
            or groups[-1][-1][1].rstrip()[-1:] in ".?!"
        ):
            groups.append([])
        groups[-1].append((t, w.strip()))
    out = []
    for i, g in enumerate(groups):
        end = g[-1][0] + CAPTION_HOLD_S
        if i + 1 < len(groups):
            end = min(end, groups[i + 1][0][0])
        out.append(_Phrase(g[0][0], end, tuple(g)))
    return out


@dataclass(frozen=True)
class Bands:
    """Rows the overlay may draw on: `top` rows at the top, `bottom` rows at the bottom."""

    top: int
    bottom: int


def overlay_bands(height: int) -> Bands:
    """The frame's overlay rows; everything between them is the robot's."""
    s = _scale(height)
    return Bands(top=int(s * 46), bottom=int(s * 78))


def _scale(height: int) -> float:
    return height / 480.0


class Overlay:
    """Draws captions, gesture labels, alerts and the time into frames."""

    def __init__(self, timeline: Timeline, width: int, height: int, *, sheet: bool = False):
        self.timeline = timeline
        self.width, self.height = width, height
        self.sheet = sheet
        s = _scale(height)
        self.pad = max(2, int(8 * s))
        self.caption_font = load_font(max(8, int(22 * s)), bold=True)
        self.label_font = load_font(max(8, int(19 * s)), bold=True)
        self.small_font = load_font(max(7, int(15 * s)))
        self.bands = overlay_bands(height)
        self.phrases = _phrases(timeline.words)
        self.lead = GESTURE_LEAD_S if sheet else 0.0

    def draw(self, frame: np.ndarray, t: float) -> np.ndarray:
        from PIL import Image, ImageDraw

        boxes: list[tuple[int, int, int, int, float]] = []  # x0, y0, x1, y1, darkness
        texts: list[tuple[tuple[int, int], str, object, tuple[int, int, int]]] = []
        self._time_stamp(t, boxes, texts)
        y = self._gesture(t, boxes, texts)
        self._alerts(t, y, boxes, texts)
        self._caption(t, boxes, texts)
        for x0, y0, x1, y1, dark in boxes:
            x0, y0, x1, y1 = max(0, x0), max(0, y0), min(self.width, x1), min(self.height, y1)
            if dark < 0:  # a filled highlight box (the stroke flash)
                frame[y0:y1, x0:x1] = (255, 196, 40)
            else:
                frame[y0:y1, x0:x1] = (frame[y0:y1, x0:x1] * dark).astype(np.uint8)
        img = Image.fromarray(frame)
        d = ImageDraw.Draw(img)
        for xy, s, font, color in texts:
            d.text(xy, s, font=font, fill=color)
        return np.asarray(img)

    def _text_box(
        self,
        x: int,
        y: int,
        s: str,
        font,
        color,
        boxes,
        texts,
        dark: float = 0.35,
        right: bool = False,
    ) -> int:
        """A text with a dark box behind it at (x, y) (x is the right edge if right); its bottom."""
        _, _, w, h = font.getbbox(s)
        if right:
            x = x - w - 2 * self.pad
        boxes.append((x, y, x + w + 2 * self.pad, y + h + self.pad, dark))
        texts.append(((x + self.pad, y + self.pad // 2), s, font, color))
        return y + h + self.pad

    def _time_stamp(self, t: float, boxes, texts) -> None:
        s = f"t = {t:.2f} s" if self.sheet else f"{t:5.2f} s"
        self._text_box(
            self.width - self.pad,
            self.pad,
            s,
            self.small_font,
            (235, 235, 235),
            boxes,
            texts,
            right=True,
        )

    def _gesture(self, t: float, boxes, texts) -> int:
        g = self.timeline.gesture_at(t, self.lead)
        if g is None:
            return self.pad
        stroke, label = g
        if not self.sheet and 0.0 <= t - stroke < FLASH_S:
            _, _, x1, y1 = self.label_font.getbbox(label)
            boxes.append(
                (self.pad, self.pad, self.pad + x1 + 2 * self.pad, self.pad + y1 + self.pad, -1.0)
            )
            texts.append(
                ((2 * self.pad, self.pad + self.pad // 2), label, self.label_font, (20, 20, 20))
            )
            return self.pad + y1 + self.pad
        return self._text_box(
            self.pad, self.pad, label, self.label_font, (255, 196, 40), boxes, texts
        )

    def _alerts(self, t: float, y: int, boxes, texts) -> None:
        for ta, s in self.timeline.alerts:
            if ta <= t < ta + ALERT_HOLD_S:
                y = self._text_box(
                    self.pad, y + self.pad // 2, s, self.small_font, (255, 110, 100), boxes, texts
                )

    def _caption(self, t: float, boxes, texts) -> None:
        phrase = next((p for p in self.phrases if p.start <= t < p.end), None)
        if phrase is None:
            return
        said = [w for tw, w in phrase.words if tw <= t]
        font = self.caption_font
        space = font.getlength(" ")
        max_w = self.width - 4 * self.pad
        lines: list[list[str]] = [[]]
        width = 0.0
        for w in said:
            lw = font.getlength(w)
            if lines[-1] and width + space + lw > max_w:
                lines.append([])
                width = 0.0
            width += (space if lines[-1] else 0.0) + lw
            lines[-1].append(w)
        lines = lines[-2:]  # the newest words stay on screen
        line_h = font.getbbox("Hg")[3] + self.pad // 2
        y0 = self.height - self.pad - len(lines) * line_h - self.pad
        widest = max(sum(font.getlength(w) for w in ln) + space * (len(ln) - 1) for ln in lines)
        x0 = int((self.width - widest) / 2)
        boxes.append((x0 - self.pad, y0, int(x0 + widest + self.pad), self.height - self.pad, 0.35))
        y = y0 + self.pad // 2
        for li, ln in enumerate(lines):
            x = x0
            for wi, w in enumerate(ln):
                newest = li == len(lines) - 1 and wi == len(ln) - 1
                texts.append(((int(x), y), w, font, (255, 220, 70) if newest else (245, 245, 245)))
                x += font.getlength(w) + space
            y += line_h
