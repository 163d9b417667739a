"""The fit report: one self-contained HTML file, and its images beside it.

``DIR/report.html`` embeds every image as a ``data:image/png;base64`` URI
and uses no external CSS, script or font, so the one file can be mailed and
opened offline. The same images are written as PNGs under ``DIR/report/``:
``<key>_target.png``, ``<key>_fit.png`` (with the edit locators drawn where
they project), ``<key>_plain.png`` and ``<key>_diff.png``.

Tone images use one fixed palette (:data:`TONE_COLOURS`): shadow dark, lit
light, highlight white, outline black, off the mesh transparent (shown over
a checkerboard in the page); pixels of the mesh that the painting does not
care for are hatched. The difference image (:data:`DIFF_COLOURS`) is grey
where fit and painting agree (darker in shadow), red where the fit says
shadow but the painting is lit, blue where the fit is lit but the painting
is shadow, orange where they disagree between lit and highlight.

Images are enlarged by a whole factor (nearest neighbour) to about 384
pixels so that the locators' names can be read. No label covers another
(:func:`draw_locators` places each beside its marker where there is room,
with a leader line when it had to move). Misfits (:func:`misfits`: regions
of wrong pixels at least 2 pixels thick and ``MISFIT_FRACTION`` of the key)
are circled and numbered in the difference image. Every solve status is
shown with what it means and whether to worry (:data:`STATUS_TEXT`).

*Edits* (``fit._cards``): one card per edit, ``edit_<name>.png`` and its
section: what it does, where, the painted regions it serves, its values at
each key.

*Between keys* (:class:`PairReport`, one per pair of neighbouring keys): a
strip ``<a>__<b>_between.png``, two rows (the fitted rig above, the plain toon
below) of the lights on the great circle between the keys, with key A's
painting and key B's at the ends of the rig row and the plain toon at the key
lights at the ends of the plain row, all seen from key A's first painting's
camera; and ``<a>__<b>_flicker.png``, the rig at the middle light with the
pixels whose tone changes more than once along the finer sweep in red. The
strip is opaque (off the mesh: the page's checkerboard drawn in), so that the
file reads on its own. *Leave one key out* is a table (``loo`` rows).
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from jaxtyping import Bool, Float, Int, UInt8

from shadingrig.rigs import HIGHLIGHT, LIT, OFF, OUTLINE, SHADOW, TONE_NAME, json_value, write_bytes_atomic, write_text_atomic
from ._cards import CARD_CSS, EditCard, card_image, card_stem, cards_html
from ._targets import png_bytes

TONE_COLOURS: dict[int, tuple[int, int, int, int]] = {
    OFF: (0, 0, 0, 0),
    SHADOW: (58, 63, 92, 255),
    LIT: (214, 210, 196, 255),
    HIGHLIGHT: (255, 255, 255, 255),
    OUTLINE: (0, 0, 0, 255),
}
"""RGBA of each tone code in report images (−1 off the mesh, transparent)."""

NOT_CARED_COLOURS: tuple[tuple[int, int, int, int], tuple[int, int, int, int]] = ((150, 150, 150, 255), (118, 118, 118, 255))
"""The two colours of the hatching on mesh pixels that the painting does not care for."""

DIFF_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "agree_shadow": (96, 96, 96, 255),
    "agree_lit": (190, 190, 190, 255),
    "fit_shadow_painted_lit": (220, 40, 40, 255),
    "fit_lit_painted_shadow": (40, 100, 235, 255),
    "lit_vs_highlight": (240, 160, 30, 255),
}
"""RGBA of the difference image's classes."""

LOCATOR_COLOURS: dict[int, tuple[int, int, int]] = {1: (255, 190, 0), -1: (0, 200, 255), 0: (200, 200, 200)}
"""Locator colour by gain sign: adds light (amber), adds shadow (cyan), zero (grey)."""

DISPLAY_SIZE = 384
"""Images are enlarged by a whole factor to about this many pixels on their longer side (at most 8×)."""

Locator = tuple[str, tuple[float, float] | None, float]
"""``(edit name, (x, y) in pixels or None where behind the camera, gain sign)``."""

STRIP_CELL = 160
"""Strip cells are enlarged by a whole factor to about this many pixels on their longer side (at most 8×)."""

FLICKER_COLOUR: tuple[int, int, int, int] = (220, 40, 40, 255)
"""Pixels whose tone changes more than once along a sweep, in the flicker image."""

FLAG_STABILITY = 0.005
"""A pair is flagged (in red) where the rig's stability figure exceeds the plain toon's by more than this."""


def flagged(rig: float, plain: float) -> bool:
    """Whether a pair's rig flickers noticeably more than the plain toon on the same sweep (``FLAG_STABILITY``)."""
    return float(rig) - float(plain) > FLAG_STABILITY


@dataclass(frozen=True, eq=False)
class KeyReport:
    """What the report shows of one keyframe (one fitted key seen from one camera).

    **Fields:**

    - ``name``: the keyframe; ``light``: unit ``(3,)`` towards the light.
    - ``target``: painted labels ``(H, W)`` (−1 not cared, 0, 1, 2).
    - ``fitted``, ``plain``: tone images ``(H, W)`` of the fitted rig and of
      the plain toon (−1 off the mesh).
    - ``mesh_mask``: bool ``(H, W)``; ``care``: bool ``(H, W)`` cared-for mesh pixels.
    - ``locators``: ``(edit name, (x, y) or None, gain sign)`` per edit, ``(x,
      y)`` in pixel coordinates of the image (``x`` right, ``y`` down, pixel
      ``(i, j)``'s centre at ``(j + ½, i + ½)``, ``Camera.project``), ``None``
      where the locator is behind the camera.
    - ``metrics``: at least ``iou``, ``accuracy``, ``boundary_px`` (``key_metrics``).
    - ``iterations``, ``time`` (wall-clock seconds), ``status`` of the solve.
    """

    name: str
    light: Float[np.ndarray, "3"]
    target: Int[np.ndarray, "H W"]
    fitted: Int[np.ndarray, "H W"]
    plain: Int[np.ndarray, "H W"]
    mesh_mask: Bool[np.ndarray, "H W"]
    care: Bool[np.ndarray, "H W"]
    locators: Sequence[Locator] = ()
    metrics: Mapping[str, float] = field(default_factory=dict)
    iterations: int | None = None
    time: float | None = None
    status: str = ""


@dataclass(frozen=True, eq=False)
class PairReport:
    """What the report shows between two neighbouring keys ``a`` and ``b``, all from one camera.

    **Fields:**

    - ``a``, ``b``: the key names; ``camera``: the painting whose camera every
      image uses (key ``a``'s first); ``angle_deg``: the angle between the keys' lights.
    - ``ts``: the strip's fractions of the way from ``a`` to ``b`` (``(T,)``, e.g. 1/6 … 5/6).
    - ``rig``, ``plain``: tone images ``(T, H, W)`` of the fitted rig and of the plain toon at those lights.
    - ``ends``: ``(rig row left, rig row right, plain row left, plain row right)``, each
      ``(H, W)``: normally key ``a``'s painting, key ``b``'s painting (labels, −1 not
      painted) and the plain toon at the two key lights. ``end_labels``: their
      column headers (``a`` and ``b`` side); ``ends_painted``: whether each rig-row
      end is a painting (its unpainted mesh pixels are hatched).
    - ``mesh_mask``: bool ``(H, W)``.
    - ``sweep_lights``: how many lights (ends included) the stability figures sweep;
      ``stability``, ``plain_stability``: :func:`fit._sweep.stability` of the rig and
      of the plain toon on it; ``flicker``: bool ``(H, W)``, the rig's pixels whose tone
      changes more than once there; ``middle``: the rig's tones at the middle light.
    - ``halfway_light``: the unit light halfway between the keys' (rig space): a key painted there gives the
      fit what the two paintings do not say about the lights between them (docs/report.md, "Between keys").
    """

    a: str
    b: str
    camera: str
    angle_deg: float
    ts: Float[np.ndarray, " T"]
    rig: Int[np.ndarray, "T H W"]
    plain: Int[np.ndarray, "T H W"]
    ends: tuple[Int[np.ndarray, "H W"], Int[np.ndarray, "H W"], Int[np.ndarray, "H W"], Int[np.ndarray, "H W"]]
    end_labels: tuple[str, str]
    ends_painted: tuple[bool, bool]
    mesh_mask: Bool[np.ndarray, "H W"]
    sweep_lights: int
    stability: float
    plain_stability: float
    flicker: Bool[np.ndarray, "H W"]
    middle: Int[np.ndarray, "H W"]
    halfway_light: Float[np.ndarray, " 3"]


# --------------------------------------------------------------------------- images


def _hatch(shape: tuple[int, int]) -> Bool[np.ndarray, "H W"]:
    """Diagonal stripes, 3 pixels wide, of the (enlarged) image."""
    i, j = np.indices(shape)
    return ((i + j) // 3) % 2 == 0


def _paint_uncared(out: UInt8[np.ndarray, "h w 4"], uncared: Bool[np.ndarray, "h w"]) -> None:
    h = _hatch(uncared.shape)
    out[uncared & h] = NOT_CARED_COLOURS[0]
    out[uncared & ~h] = NOT_CARED_COLOURS[1]


def tone_image_rgba(
    tones: Int[np.ndarray, "H W"],
    mesh_mask: Bool[np.ndarray, "H W"] | None = None,
    care: Bool[np.ndarray, "H W"] | None = None,
    scale: int = 1,
) -> UInt8[np.ndarray, "h w 4"]:
    """A tone or label image in :data:`TONE_COLOURS`, enlarged ``scale`` times; not-cared mesh pixels hatched.

    With ``mesh_mask``, mesh pixels outside ``care`` (or, without ``care``,
    mesh pixels of tone −1: a target's not-cared pixels) are hatched.

    **Returns:** 8-bit RGBA ``(H · scale, W · scale, 4)``.
    """
    t0 = np.asarray(tones).astype(np.int64)
    codes = np.array(sorted(TONE_COLOURS))
    colours = np.array([TONE_COLOURS[int(c)] for c in codes], dtype=np.uint8)
    at = np.clip(np.searchsorted(codes, t0), 0, len(codes) - 1)
    native = np.where((codes[at] == t0)[..., None], colours[at], 0).astype(np.uint8)  # coloured before enlarging
    out = np.ascontiguousarray(enlarge(native, scale))
    if mesh_mask is not None:
        t = enlarge(t0, scale)
        m = enlarge(np.asarray(mesh_mask, dtype=bool), scale)
        uncared = m & (t < 0) if care is None else m & ~enlarge(np.asarray(care, dtype=bool), scale)
        _paint_uncared(out, uncared)
    return out


def diff_rgba(
    fitted: Int[np.ndarray, "H W"],
    target: Int[np.ndarray, "H W"],
    care: Bool[np.ndarray, "H W"],
    mesh_mask: Bool[np.ndarray, "H W"],
    scale: int = 1,
) -> UInt8[np.ndarray, "h w 4"]:
    """The difference overlay (:data:`DIFF_COLOURS`), enlarged ``scale`` times; hatched where not cared, clear off the mesh."""
    f = enlarge(np.asarray(fitted), scale)
    t = enlarge(np.asarray(target), scale)
    m = enlarge(np.asarray(mesh_mask, dtype=bool), scale)
    c = enlarge(np.asarray(care, dtype=bool), scale) & m & (t >= 0)
    out = np.zeros(f.shape + (4,), dtype=np.uint8)
    _paint_uncared(out, m & ~c)
    out[c & (f == t) & (t == SHADOW)] = DIFF_COLOURS["agree_shadow"]
    out[c & (f == t) & (t != SHADOW)] = DIFF_COLOURS["agree_lit"]
    out[c & (f != t)] = DIFF_COLOURS["lit_vs_highlight"]
    out[c & (f == SHADOW) & (t != SHADOW)] = DIFF_COLOURS["fit_shadow_painted_lit"]
    out[c & (f != SHADOW) & (t == SHADOW)] = DIFF_COLOURS["fit_lit_painted_shadow"]
    return out


def display_scale(height: int, width: int) -> int:
    """The whole enlargement factor for report images: ``⌈384 / max(H, W)⌉`` clamped to [1, 8]."""
    return int(min(8, max(1, math.ceil(DISPLAY_SIZE / max(height, width, 1)))))


def enlarge(image: np.ndarray, scale: int) -> np.ndarray:
    """Nearest-neighbour enlargement of an ``(H, W, ...)`` array by a whole factor."""
    if scale == 1:
        return np.asarray(image)
    return np.repeat(np.repeat(np.asarray(image), scale, axis=0), scale, axis=1)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # pragma: no cover - Pillow without FreeType
        return ImageFont.load_default()


def _sign(g: float) -> int:
    return 1 if g > 0 else (-1 if g < 0 else 0)


def _free_spot(boxes: list[tuple[float, float, float, float]], x: float, y: float, tw: float, th: float, w: int, h: int,
               r: int) -> tuple[float, float]:
    """Where a label of ``tw × th`` pixels goes beside a marker at ``(x, y)`` without covering one already placed.

    Tried in order: right of the marker, left of it, then the same rows stepped down and up by a line at a
    time; the first that stays in the image and overlaps no box in ``boxes`` wins (else right of the marker).
    """

    def fits(tx: float, ty: float) -> bool:
        if tx < 0 or ty < 0 or tx + tw > w or ty + th > h:
            return False
        return all(tx + tw <= a or b <= tx or ty + th <= c or d <= ty for a, c, b, d in boxes)

    sides = (x + r + 3, x - r - 3 - tw)
    for step in range(0, 2 * (h // max(int(th), 1)) + 2):
        dy = (step + 1) // 2 * (th + 1) * (1 if step % 2 else -1) if step else 0.0
        for tx in sides:
            if fits(tx, y - th / 2 + dy):
                return tx, y - th / 2 + dy
    tx = sides[0] if sides[0] + tw < w else sides[1]
    return tx, y - th / 2


_MARKER_R = 6


def _marks(locators: Sequence[Locator], scale: int, w: int, h: int, r: int) -> list[tuple[str, float, float, bool, int]]:
    """``(name, x, y, inside, sign)`` of each drawn locator, in enlarged pixels, off-image ones held at the border."""
    out = []
    for name, xy, gain in locators:
        if xy is None or not all(math.isfinite(v) for v in xy):
            continue
        x, y = float(xy[0]) * scale, float(xy[1]) * scale
        inside = 0 <= x <= w and 0 <= y <= h
        x, y = float(min(max(x, r + 1), w - r - 2)), float(min(max(y, r + 1), h - r - 2))  # held at the border: an int
        out.append((name, x, y, inside, _sign(float(gain))))
    return out


def _label_boxes(draw, marks, boxes: list, w: int, h: int, r: int, font) -> list[tuple[str, tuple[float, float, float, float]]]:
    """Each mark's label text and its box ``(x0, y0, x1, y1)``, placed in turn by ``_free_spot`` (``boxes`` grows)."""
    out = []
    for name, x, y, inside, _ in marks:
        label = name if inside else f"{name} (off image)"
        tw, th = draw.textlength(label, font=font) + 4, 16.0
        tx, ty = _free_spot(boxes, x, y, tw, th, w, h, r)
        boxes.append((tx, ty, tx + tw, ty + th))
        out.append((label, boxes[-1]))
    return out


def locator_label_boxes(size: tuple[int, int], locators: Sequence[Locator], scale: int) -> list[tuple[str, tuple[float, float, float, float]]]:
    """Where :func:`draw_locators` puts each label in an image of ``size`` ``(w, h)``: ``(text, (x0, y0, x1, y1))``."""
    from PIL import Image, ImageDraw

    w, h = size
    draw = ImageDraw.Draw(Image.new("RGBA", (w, h)))
    marks = _marks(locators, scale, w, h, _MARKER_R)
    boxes = [(x - _MARKER_R - 1, y - _MARKER_R - 1, x + _MARKER_R + 1, y + _MARKER_R + 1) for _, x, y, _, _ in marks]
    return _label_boxes(draw, marks, boxes, w, h, _MARKER_R, _font(12))


def draw_locators(rgba: UInt8[np.ndarray, "h w 4"], locators: Sequence[Locator], scale: int,
                  labels: bool = True) -> UInt8[np.ndarray, "h w 4"]:
    """Draw each locator (circle with ``+`` or ``−`` by gain sign, and its name) into an enlarged image.

    ``(x, y)`` are pixel coordinates of the original image; they are
    multiplied by ``scale``. Locators outside the image are drawn at the
    nearest border with their name and ``(off image)``; those behind the
    camera (``None``) are not drawn (the page lists them). No label covers
    another or a marker: each goes beside its marker where there is room
    (``_free_spot``); a label moved off its marker's row gets a thin leader
    line to it. ``labels=False`` draws the markers only.
    """
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(rgba, dtype=np.uint8), "RGBA")
    draw = ImageDraw.Draw(img)
    w, h = img.size
    font = _font(12)
    r = _MARKER_R
    marks = _marks(locators, scale, w, h, r)
    boxes = [(x - r - 1, y - r - 1, x + r + 1, y + r + 1) for _, x, y, _, _ in marks]
    for name, x, y, _, s in marks:
        colour = LOCATOR_COLOURS[s]
        draw.ellipse((x - r, y - r, x + r, y + r), outline=(0, 0, 0, 255), width=4)
        draw.ellipse((x - r, y - r, x + r, y + r), outline=colour + (255,), width=2)
        draw.line((x - 3, y, x + 3, y), fill=colour + (255,), width=2)
        if s > 0:
            draw.line((x, y - 3, x, y + 3), fill=colour + (255,), width=2)
    if not labels:
        return np.asarray(img)
    for (name, x, y, inside, s), (label, (tx, ty, tx1, ty1)) in zip(marks, _label_boxes(draw, marks, boxes, w, h, r, font)):
        colour = LOCATOR_COLOURS[s]
        th = ty1 - ty
        if abs(ty + th / 2 - y) > th / 2:
            ax = tx if tx > x else tx1
            draw.line((x, y, ax, ty + th / 2), fill=colour + (255,), width=1)
        draw.text((tx + 2, ty + 1), label, fill=colour + (255,), font=font, stroke_width=2, stroke_fill=(0, 0, 0, 255))
    return np.asarray(img)


MISFIT_FRACTION = 0.002
"""A misfit is circled where it covers at least this fraction of the key's cared-for mesh pixels (and 3 pixels)."""

MISFIT_MAX = 9
"""At most this many misfits are circled per key (the largest)."""

MISFIT_COLOUR: tuple[int, int, int, int] = (255, 214, 0, 255)
"""The circles around misfits in the difference image (yellow, outlined black)."""


@dataclass(frozen=True)
class Misfit:
    """One region where the fit and the painting disagree: ``index`` (1 the largest), ``centre`` ``(x, y)`` and
    ``radius`` in pixels of the key's image, ``pixels`` it covers, ``kind`` (a :data:`DIFF_COLOURS` class)."""

    index: int
    centre: tuple[float, float]
    radius: float
    pixels: int
    kind: str


MISFIT_TEXT = {
    "fit_shadow_painted_lit": "fit shadow, painted lit",
    "fit_lit_painted_shadow": "fit lit, painted shadow",
    "lit_vs_highlight": "lit vs highlight",
}


def misfits(fitted: Int[np.ndarray, "H W"], target: Int[np.ndarray, "H W"], care: Bool[np.ndarray, "H W"],
            mesh_mask: Bool[np.ndarray, "H W"]) -> list[Misfit]:
    """The regions where fit and painting disagree that are worth a look, largest first.

    Wrong pixels (cared for, on the mesh, fit tone ≠ painted tone) are opened by a 2 × 2 square (what is left is
    at least 2 pixels thick: the one-pixel seams along a shadow's edge, which the boundary error measures, go),
    joined 8-connected, and each region of at least ``max(3, MISFIT_FRACTION · cared pixels)`` pixels is one
    misfit (``MISFIT_MAX`` at most); its ``kind`` is the commonest of its pixels' classes.
    """
    from scipy import ndimage

    f, t = np.asarray(fitted), np.asarray(target)
    cared = np.asarray(care, bool) & np.asarray(mesh_mask, bool) & (t >= 0)
    wrong = cared & (f != t)
    thick = ndimage.binary_opening(wrong, structure=np.ones((2, 2), bool))
    comp, n = ndimage.label(thick, structure=np.ones((3, 3), bool))
    floor = max(3, int(math.ceil(MISFIT_FRACTION * np.count_nonzero(cared))))
    found = []
    for k in range(1, n + 1):
        m = comp == k
        area = int(np.count_nonzero(m))
        if area < floor:
            continue
        ii, jj = np.nonzero(m)
        cx, cy = float(jj.mean()) + 0.5, float(ii.mean()) + 0.5
        radius = float(np.sqrt(np.max((jj + 0.5 - cx) ** 2 + (ii + 0.5 - cy) ** 2))) + 1.5
        shadow_lit = int(np.count_nonzero(m & (f == SHADOW) & (t != SHADOW)))
        lit_shadow = int(np.count_nonzero(m & (f != SHADOW) & (t == SHADOW)))
        other = area - shadow_lit - lit_shadow
        kind = max((shadow_lit, "fit_shadow_painted_lit"), (lit_shadow, "fit_lit_painted_shadow"), (other, "lit_vs_highlight"))[1]
        found.append(((cx, cy), radius, area, kind))
    found.sort(key=lambda c: -c[2])
    return [Misfit(i + 1, c, r, a, kd) for i, (c, r, a, kd) in enumerate(found[:MISFIT_MAX])]


def circle_misfits(rgba: UInt8[np.ndarray, "h w 4"], found: Sequence[Misfit], scale: int) -> UInt8[np.ndarray, "h w 4"]:
    """Circle each misfit (yellow ring outlined black, at least 10 pixels across) and number it, in an enlarged image."""
    from PIL import Image, ImageDraw

    img = Image.fromarray(np.ascontiguousarray(rgba, dtype=np.uint8), "RGBA")
    draw = ImageDraw.Draw(img)
    font = _font(12)
    for m in found:
        x, y = m.centre[0] * scale, m.centre[1] * scale
        r = max(m.radius * scale, 10.0)
        draw.ellipse((x - r, y - r, x + r, y + r), outline=(0, 0, 0, 255), width=5)
        draw.ellipse((x - r, y - r, x + r, y + r), outline=MISFIT_COLOUR, width=3)
        tx = x + r * 0.72 + 2
        ty = max(0.0, y - r * 0.72 - 14)
        draw.text((tx, ty), str(m.index), fill=MISFIT_COLOUR, font=font, stroke_width=2, stroke_fill=(0, 0, 0, 255))
    return np.asarray(img)


def key_images(key: KeyReport) -> dict[str, UInt8[np.ndarray, "h w 4"]]:
    """The four enlarged RGBA images of a key: ``target``, ``fit`` (with locators), ``plain``, ``diff`` (misfits circled)."""
    s = display_scale(*np.shape(key.target))
    return {
        "target": tone_image_rgba(key.target, key.mesh_mask, key.care, s),
        "fit": draw_locators(tone_image_rgba(key.fitted, scale=s), key.locators, s),
        "plain": tone_image_rgba(key.plain, scale=s),
        "diff": circle_misfits(diff_rgba(key.fitted, key.target, key.care, key.mesh_mask, s),
                               misfits(key.fitted, key.target, key.care, key.mesh_mask), s),
    }


def strip_scale(height: int, width: int) -> int:
    """The whole enlargement factor of strip cells: ``⌈160 / max(H, W)⌉`` clamped to [1, 8]."""
    return int(min(8, max(1, math.ceil(STRIP_CELL / max(height, width, 1)))))


def fraction_text(t: float) -> str:
    """A fraction of the way between keys as a short label (``1/6``, ``1/2``, ``0.37``)."""
    from fractions import Fraction

    f = Fraction(float(t)).limit_denominator(64)
    if abs(float(f) - float(t)) < 1e-9 and f.denominator <= 32:
        return str(f.numerator) if f.denominator == 1 else f"{f.numerator}/{f.denominator}"
    return f"{float(t):.2f}"


_STRIP_BG = (250, 250, 250, 255)
_STRIP_TEXT = (40, 40, 40, 255)
_CHECKER = ((255, 255, 255, 255), (236, 236, 236, 255))
_DIVIDER = (170, 170, 170, 255)
_GAP, _END_GAP, _HEAD, _LEFT = 4, 12, 18, 46


def _checker(height: int, width: int) -> UInt8[np.ndarray, "h w 4"]:
    """The page's checkerboard (8-pixel squares) as an opaque RGBA image."""
    i, j = np.indices((height, width))
    dark = (((i // 8) + (j // 8)) % 2 == 1)[..., None]
    return np.where(dark, np.array(_CHECKER[1], np.uint8), np.array(_CHECKER[0], np.uint8))


def _fit_text(draw, text: str, width: int, font) -> str:
    if draw.textlength(text, font=font) <= width:
        return text
    while text and draw.textlength(text + "…", font=font) > width:
        text = text[:-1]
    return text + "…"


def strip_layout(pair: PairReport) -> dict[str, Any]:
    """Where the strip's cells go: ``scale``, ``cell`` (w, h), ``size`` (w, h) and the cells' ``x`` offsets."""
    h, w = np.shape(pair.mesh_mask)
    s = strip_scale(h, w)
    cw, ch = w * s, h * s
    n = len(pair.ts)
    xs = [_LEFT]
    x = _LEFT + cw + _END_GAP
    for _ in range(n):
        xs.append(x)
        x += cw + _GAP
    xs.append(x - _GAP + _END_GAP)
    width = xs[-1] + cw
    height = _HEAD + 2 * ch + _GAP
    return {"scale": s, "cell": (cw, ch), "size": (width, height), "x": xs, "y": (_HEAD, _HEAD + ch + _GAP)}


def strip_image(pair: PairReport) -> UInt8[np.ndarray, "h w 4"]:
    """The between-keys strip: column headers, then the rig row and the plain row (see the module docstring)."""
    from PIL import Image, ImageDraw

    lay = strip_layout(pair)
    s = lay["scale"]
    cw, ch = lay["cell"]
    canvas = np.empty((lay["size"][1], lay["size"][0], 4), np.uint8)
    canvas[:] = _STRIP_BG
    mask = np.asarray(pair.mesh_mask, bool)
    checker = _checker(ch, cw)

    def put(tones, painted: bool, x: int, y: int) -> None:
        rgba = tone_image_rgba(tones, mask if painted else None, None, s)  # alpha is 0 or 255
        canvas[y : y + ch, x : x + cw] = np.where(rgba[..., 3:4] == 0, checker, rgba)

    top = [(pair.ends[0], pair.ends_painted[0])] + [(t, False) for t in pair.rig] + [(pair.ends[1], pair.ends_painted[1])]
    bottom = [(pair.ends[2], False)] + [(t, False) for t in pair.plain] + [(pair.ends[3], False)]
    y0, y1 = lay["y"]
    for x, a, b in zip(lay["x"], top, bottom):
        put(*a, x, y0)
        put(*b, x, y1)
    img = Image.fromarray(canvas, "RGBA")
    draw = ImageDraw.Draw(img)
    for x in (lay["x"][1] - _END_GAP // 2 - 1, lay["x"][-1] - _END_GAP // 2 - 1):  # the keys' columns set apart
        draw.line((x, y0, x, y1 + ch - 1), fill=_DIVIDER, width=1)
    font = _font(12)
    heads = [pair.end_labels[0]] + [fraction_text(t) for t in pair.ts] + [pair.end_labels[1]]
    for x, text in zip(lay["x"], heads):
        t = _fit_text(draw, text, cw - 2, font)
        tw = draw.textlength(t, font=font)
        draw.text((x + (cw - tw) / 2, 2), t, fill=_STRIP_TEXT, font=font)
    for y, text in ((y0, "rig"), (y1, "plain")):
        draw.text((4, y + ch / 2 - 7), text, fill=_STRIP_TEXT, font=font)
    return np.asarray(img)


def flicker_image(pair: PairReport, scale: int | None = None) -> UInt8[np.ndarray, "h w 4"]:
    """The rig at the middle light (faded), its pixels that change tone more than once along the sweep in red."""
    h, w = np.shape(pair.mesh_mask)
    s = strip_scale(h, w) if scale is None else scale
    out = tone_image_rgba(pair.middle, scale=s)
    out[..., :3] = (out[..., :3].astype(np.uint16) + 255) // 2
    out[enlarge(np.asarray(pair.flicker, bool), s)] = FLICKER_COLOUR
    return out


def pair_images(pair: PairReport) -> dict[str, UInt8[np.ndarray, "h w 4"]]:
    """The two images of a pair: ``between`` (the strip) and ``flicker``."""
    return {"between": strip_image(pair), "flicker": flicker_image(pair)}


# --------------------------------------------------------------------------- page

_CSS = """
body{font:14px/1.4 system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:24px;color:#222;background:#fafafa}
h1{font-size:22px;margin:0 0 12px} h2{font-size:18px;margin:28px 0 8px} h3{font-size:16px;margin:0 0 6px}
table{border-collapse:collapse;margin:6px 0 12px} th,td{border:1px solid #ccc;padding:3px 8px;text-align:left}
th{background:#eee} td.num{text-align:right;font-variant-numeric:tabular-nums}
section.key{background:#fff;border:1px solid #ddd;border-radius:6px;padding:12px 16px;margin:16px 0}
.row{display:flex;flex-wrap:wrap;gap:12px} figure{margin:0} figcaption{font-size:12px;color:#555;text-align:center}
img.tone{image-rendering:pixelated;display:block;border:1px solid #bbb;
 background-color:#fff;background-image:linear-gradient(45deg,#ddd 25%,transparent 25%,transparent 75%,#ddd 75%),
 linear-gradient(45deg,#ddd 25%,transparent 25%,transparent 75%,#ddd 75%);background-size:16px 16px;background-position:0 0,8px 8px}
.sw{display:inline-block;width:12px;height:12px;border:1px solid #888;vertical-align:middle;margin:0 4px 0 10px}
.legend{font-size:12px;color:#444} .status-converged{color:#1a7f37} .status-other{color:#9a6700}
section.pair{background:#fff;border:1px solid #ddd;border-radius:6px;padding:12px 16px;margin:16px 0}
img.strip{image-rendering:pixelated;display:block;max-width:100%;height:auto;border:1px solid #bbb}
.flag{color:#b42318}
"""

IMAGE_CAPTIONS: dict[str, str] = {
    "target": "painted target",
    "fit": "fit, with edit locators",
    "plain": "plain toon (no edits)",
    "diff": "difference",
}


def _fmt(v: Any, digits: str = ".4g") -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return "nan" if not math.isfinite(float(v)) else format(float(v), digits)
    if isinstance(v, (Mapping, list, tuple, np.ndarray)):
        return json.dumps(json_value(v, non_finite="text", other="text"))  # a cell shows "nan", never fails
    return str(v)


METRIC_FORMATS: dict[str, tuple[str, str]] = {
    "iou": ("shadow IoU", ".3f"),
    "accuracy": ("accuracy", ".3f"),
    "boundary_px": ("boundary error (px)", ".2f"),
}
"""Label and format of the standard metrics in the report (other metrics: ``.4g``)."""


def format_metric(name: str, value: Any) -> str:
    """A metric value as the report prints it (``iou`` and ``accuracy`` 3 decimals, ``boundary_px`` 2)."""
    return _fmt(value, METRIC_FORMATS.get(name, ("", ".4g"))[1])


def _status_class(status: str) -> str:
    return "status-converged" if status.lower() in ("converged", "ok", "success", "successful") else "status-other"


STATUS_TEXT: dict[str, tuple[str, str]] = {
    "converged": (
        "every stage of the solve stopped because its steps no longer changed the rig (Levenberg-Marquardt's tolerance)",
        "nothing to worry about; judge the key by its IoU and the difference image",
    ),
    "max steps": (
        "at least one stage of the solve used its whole step budget while still moving the rig a little; the rig "
        "is the best full-size answer the fit found",
        "worry only if this key's IoU is below the min IoU or the difference image has circled misfits: then fit "
        "again with --init DIR/rig.json, which carries on from this rig, or paint the key more plainly",
    ),
}
"""Per solve status: ``(what it means, whether to worry)``, shown beside it in the report."""


def status_meaning(status: str) -> str:
    """One sentence on a solve status: what it means and whether to worry (``STATUS_TEXT``; unknown ones say so)."""
    what, worry = STATUS_TEXT.get(status.lower(), (f"the solver reported {status!r}", "see its iterations and IoU"))
    return f"{what}: {worry}."


def _status_cell(status: str) -> str:
    e = html.escape
    title = f' title="{e(status_meaning(status))}"' if status else ""
    return f'<td class="{_status_class(status)}"{title}>{e(status or "–")}</td>'


def _status_notes(statuses: Sequence[str]) -> str:
    """A list of the statuses seen, each with its meaning (under the keyframes table)."""
    e = html.escape
    seen = list(dict.fromkeys(s for s in statuses if s))
    if not seen:
        return ""
    items = "".join(f'<li><span class="{_status_class(s)}">{e(s)}</span>: {e(status_meaning(s))}</li>' for s in seen)
    return f'<ul class="statuses">{items}</ul>'


def _light_text(light: Any) -> str:
    return "[" + ", ".join(f"{float(c):.3f}" for c in np.asarray(light, dtype=np.float64).reshape(-1)) + "]"


def _data_uri(png: bytes) -> str:
    return "data:image/png;base64," + base64.b64encode(png).decode("ascii")


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip(".") or "key"


def _file_stems(names: Sequence[str]) -> list[str]:
    out: list[str] = []
    for n in names:
        s = base = _safe(n)
        i = 2
        while s in out:
            s, i = f"{base}_{i}", i + 1
        out.append(s)
    return out


def _legend() -> str:
    e = html.escape

    def sw(c: tuple[int, int, int, int], label: str) -> str:
        return f'<span class="sw" style="background:rgb({c[0]},{c[1]},{c[2]})"></span>{e(label)}'

    tones = "".join(sw(TONE_COLOURS[c], TONE_NAME[c]) for c in (SHADOW, LIT, HIGHLIGHT)) + sw(NOT_CARED_COLOURS[0], "not painted (hatched)")
    diff = (
        sw(DIFF_COLOURS["agree_shadow"], "agree, shadow")
        + sw(DIFF_COLOURS["agree_lit"], "agree, lit")
        + sw(DIFF_COLOURS["fit_shadow_painted_lit"], "fit shadow, painted lit")
        + sw(DIFF_COLOURS["fit_lit_painted_shadow"], "fit lit, painted shadow")
        + sw(DIFF_COLOURS["lit_vs_highlight"], "lit vs highlight")
    )
    loc = (
        f'<span class="sw" style="border-radius:50%;border:2px solid rgb{LOCATOR_COLOURS[1]}"></span>edit adds light (+)'
        f'<span class="sw" style="border-radius:50%;border:2px solid rgb{LOCATOR_COLOURS[-1]}"></span>edit adds shadow (−)'
    )
    return f'<p class="legend">Tones:{tones}</p><p class="legend">Difference:{diff}</p><p class="legend">Locators:{loc}</p>'


def _metrics_table(keys: Sequence[KeyReport], stems: Sequence[str]) -> str:
    e = html.escape
    head = "".join(f"<th>{e(METRIC_FORMATS[m][0])}</th>" for m in METRIC_FORMATS)
    rows = []
    for k, stem in zip(keys, stems):
        cells = "".join(f'<td class="num">{e(format_metric(m, k.metrics.get(m)))}</td>' for m in METRIC_FORMATS)
        rows.append(
            f'<tr><td><a href="#key-{e(stem)}">{e(k.name)}</a></td><td>{e(_light_text(k.light))}</td>{cells}'
            f'<td class="num">{e(_fmt(k.iterations))}</td><td class="num">{e(_fmt(k.time, ".1f"))}</td>'
            f'{_status_cell(k.status)}</tr>'
        )
    return (
        f"<table><thead><tr><th>keyframe</th><th>light</th>{head}<th>iterations</th><th>time (s)</th><th>status</th></tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>{_status_notes([k.status for k in keys])}"
    )


def _summary_table(summary: Mapping[str, Any]) -> str:
    e = html.escape
    rows = "".join(f"<tr><th>{e(str(k))}</th><td>{e(_fmt(v))}</td></tr>" for k, v in summary.items())
    return f'<table class="summary"><tbody>{rows}</tbody></table>'


def _misfits_html(key: KeyReport) -> str:
    """What the difference image circles (``misfits``), or that nothing needs circling."""
    e = html.escape
    found = misfits(key.fitted, key.target, key.care, key.mesh_mask)
    if not found:
        return ("<p>No misfit circled: where fit and painting differ it is by seams one pixel wide along the edges "
                "(the boundary error) or specks.</p>")
    items = ", ".join(f"{m.index}: {m.pixels} px, {MISFIT_TEXT[m.kind]}" for m in found)
    return f'<p class="misfits">Misfits circled in the difference image ({e(items)}).</p>'


def _key_section(key: KeyReport, stem: str, pngs: Mapping[str, bytes], sizes: Mapping[str, tuple[int, int]]) -> str:
    e = html.escape
    figs = []
    for kind, caption in IMAGE_CAPTIONS.items():
        w, h = sizes[kind]
        figs.append(
            f'<figure><img class="tone" src="{_data_uri(pngs[kind])}" width="{w}" height="{h}" '
            f'alt="{e(key.name)}: {e(caption)}"><figcaption>{e(caption)}</figcaption></figure>'
        )
    behind = [n for n, xy, _ in key.locators if xy is None]
    behind_html = f"<p>Behind the camera (not drawn): {e(', '.join(behind))}</p>" if behind else ""
    behind_html += _misfits_html(key)
    rows = "".join(f'<tr><th>{e(METRIC_FORMATS.get(m, (m, ""))[0])}</th><td class="num">{e(format_metric(m, v))}</td></tr>' for m, v in key.metrics.items())
    rows += f'<tr><th>iterations</th><td class="num">{e(_fmt(key.iterations))}</td></tr>'
    rows += f'<tr><th>time (s)</th><td class="num">{e(_fmt(key.time, ".1f"))}</td></tr>'
    rows += f'<tr><th>status</th>{_status_cell(key.status)}</tr>'
    if key.status:
        rows += f'<tr><th>what it means</th><td>{e(status_meaning(key.status))}</td></tr>'
    edits = ""
    if key.locators:
        items = "".join(
            f"<li>{e(n)} ({'adds light' if _sign(float(g)) > 0 else 'adds shadow' if _sign(float(g)) < 0 else 'zero gain'})"
            f"{'' if xy is None else f' at ({float(xy[0]):.1f}, {float(xy[1]):.1f}) px'}</li>"
            for n, xy, g in key.locators
        )
        edits = f"<details><summary>{len(key.locators)} edits</summary><ul>{items}</ul></details>"
    return (
        f'<section class="key" id="key-{e(stem)}"><h3>{e(key.name)}</h3>'
        f"<p>light {e(_light_text(key.light))}</p>"
        f'<div class="row">{"".join(figs)}</div>{behind_html}'
        f"<table><tbody>{rows}</tbody></table>{edits}</section>"
    )


def _percent(v: float) -> str:
    return f"{100.0 * float(v):.2f} %"


def pair_stem(pair: PairReport) -> str:
    """The file stem of a pair's images, ``<a>__<b>`` made safe."""
    return f"{_safe(pair.a)}__{_safe(pair.b)}"


def _pair_title(pair: PairReport) -> str:
    return f"{pair.a} → {pair.b}"


def _pairs_table(pairs: Sequence[PairReport], stems: Sequence[str]) -> str:
    e = html.escape
    rows = []
    for p, stem in zip(pairs, stems):
        flag = ' class="num flag"' if flagged(p.stability, p.plain_stability) else ' class="num"'
        rows.append(
            f'<tr><td><a href="#pair-{e(stem)}">{e(_pair_title(p))}</a></td><td class="num">{p.angle_deg:.1f}°</td>'
            f"<td{flag}>{e(_percent(p.stability))}</td><td class=\"num\">{e(_percent(p.plain_stability))}</td></tr>"
        )
    return (
        "<table><thead><tr><th>neighbouring keys</th><th>angle</th><th>rig: pixels that flip more than once</th>"
        f"<th>plain toon: the same</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _pair_section(pair: PairReport, stem: str, pngs: Mapping[str, bytes], sizes: Mapping[str, tuple[int, int]]) -> str:
    e = html.escape
    title = _pair_title(pair)
    ts = ", ".join(fraction_text(t) for t in pair.ts)
    w, h = sizes["between"]
    strip = (
        f'<figure><img class="strip" src="{_data_uri(pngs["between"])}" width="{w}" height="{h}" '
        f'alt="{e(title)}: the rig and the plain toon between the keys"><figcaption>'
        f"Top: the fitted rig at lights on the great circle from {e(pair.a)} to {e(pair.b)}, t = {e(ts)} of the way "
        f"(ends: {e(pair.end_labels[0])}, {e(pair.end_labels[1])}); bottom: the plain toon at the same lights. "
        f"All seen from the camera of painting {e(pair.camera)}, the first painting of key {e(pair.a)}.</figcaption></figure>"
    )
    fw, fh = sizes["flicker"]
    flick = (
        f'<figure><img class="tone" src="{_data_uri(pngs["flicker"])}" width="{fw}" height="{fh}" '
        f'alt="{e(title)}: pixels that change tone more than once"><figcaption>red: tone changes more than once '
        f"along {pair.sweep_lights} lights (rig at t = 1/2 beneath)</figcaption></figure>"
    )
    rows = (
        f'<tr><th>rig: pixels that flip more than once</th><td class="num{" flag" if flagged(pair.stability, pair.plain_stability) else ""}">'
        f"{e(_percent(pair.stability))}</td></tr>"
        f'<tr><th>plain toon: the same</th><td class="num">{e(_percent(pair.plain_stability))}</td></tr>'
        f'<tr><th>lights in the sweep</th><td class="num">{pair.sweep_lights} (ends included)</td></tr>'
        f'<tr><th>angle between the keys</th><td class="num">{pair.angle_deg:.1f}°</td></tr>'
        f'<tr><th>the light halfway (paint a key there to pin what plays between)</th>'
        f'<td class="num">{e(json.dumps(light_row(pair.halfway_light)))}</td></tr>'
    )
    return (
        f'<section class="pair" id="pair-{e(stem)}"><h3>{e(title)}</h3>{strip}'
        f'<div class="row">{flick}<table><tbody>{rows}</tbody></table></div></section>'
    )


def light_row(light: Float[np.ndarray, " 3"]) -> list[float]:
    """A light as a job file's keyframe takes it: ``[x, y, z]``, four decimals (the summary and the report)."""
    return [round(float(x), 4) for x in np.asarray(light, np.float64).reshape(3)]


def _loo_table(loo: Sequence[Mapping[str, Any]]) -> str:
    e = html.escape
    rows = []
    for r in loo:
        if r.get("iou") is None:
            rows.append(f"<tr><td>{e(str(r.get('key', '')))}</td><td colspan=\"5\">no refit: {e(str(r.get('error', '')))}</td></tr>")
            continue
        rows.append(
            f"<tr><td>{e(str(r.get('key', '')))}</td><td class=\"num\">{e(format_metric('iou', r.get('iou')))}</td>"
            f"<td class=\"num\">{e(format_metric('accuracy', r.get('accuracy')))}</td>"
            f"<td class=\"num\">{e(format_metric('iou', r.get('fit_iou')))}</td>"
            f"<td class=\"num\">{e(_fmt(r.get('edits')))}</td><td class=\"num\">{e(_fmt(r.get('seconds'), '.1f'))}</td></tr>"
        )
    return (
        "<p>Each key in turn left out: the rig refitted to the other keys (same settings), then scored at the "
        "left-out key's light against its paintings. Far below the fit's own IoU: the rig does not "
        "carry from its neighbours to this light, and a light between keys may look as wrong.</p>"
        "<table><thead><tr><th>key left out</th><th>shadow IoU there</th><th>accuracy there</th><th>fit's IoU (all keys)</th>"
        f"<th>edits</th><th>refit time (s)</th></tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def render_report_html(
    keys: Sequence[KeyReport],
    summary: Mapping[str, Any],
    pngs: Sequence[Mapping[str, bytes]],
    sizes: Sequence[Mapping[str, tuple[int, int]]],
    title: str = "shadingrig fit report",
    pairs: Sequence[PairReport] = (),
    pair_pngs: Sequence[Mapping[str, bytes]] = (),
    pair_sizes: Sequence[Mapping[str, tuple[int, int]]] = (),
    loo: Sequence[Mapping[str, Any]] | None = None,
    between_note: str | None = None,
    edits_html: str = "",
) -> str:
    """The report page as text, every image a data URI (see :func:`write_report`); ``edits_html``: the edit cards."""
    e = html.escape
    stems = _file_stems([k.name for k in keys])
    sections = "".join(_key_section(k, s, p, z) for k, s, p, z in zip(keys, stems, pngs, sizes))
    between = ""
    if pairs:
        pstems = _file_stems([pair_stem(p) for p in pairs])
        between = (
            "<h2>Between keys</h2>\n<p>What the rig plays at the lights between neighbouring keys (the pairs the key "
            "blend joins), next to the plain toon. A pixel whose tone changes more than once along a sweep blinks as the light "
            "moves; the plain toon's figure on the same sweep is the floor.</p>\n"
            + _pairs_table(pairs, pstems) + "\n"
            + "".join(_pair_section(p, s, g, z) for p, s, g, z in zip(pairs, pstems, pair_pngs, pair_sizes)) + "\n"
        )
    elif between_note:
        between = f"<h2>Between keys</h2>\n<p>{e(between_note)}</p>\n"
    loo_html = f"<h2>Leave one key out</h2>\n{_loo_table(loo)}\n" if loo else ""
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f'<meta name="viewport" content="width=device-width, initial-scale=1"><title>{e(title)}</title>'
        f"<style>{_CSS}{CARD_CSS}</style></head><body>\n"
        f"<h1>{e(title)}</h1>\n<h2>Summary</h2>\n{_summary_table(summary)}\n"
        f"<h2>Keyframes</h2>\n{_metrics_table(keys, stems)}\n{_legend()}\n{sections}\n"
        f"{edits_html}{between}{loo_html}"
        "</body></html>\n"
    )


def write_report(
    out_dir: str | os.PathLike[str],
    keys: Sequence[KeyReport],
    summary: Mapping[str, Any],
    *,
    pairs: Sequence[PairReport] = (),
    loo: Sequence[Mapping[str, Any]] | None = None,
    between_note: str | None = None,
    cards: Sequence[EditCard] | None = None,
    viewer: str | None = None,
) -> Path:
    """Write ``DIR/report.html`` (self-contained) and ``DIR/report/<key>_{target,fit,plain,diff}.png``.

    **Arguments:**

    - ``out_dir``: the folder, created if needed.
    - ``keys``: one :class:`KeyReport` per keyframe, in the order shown.
    - ``summary``: name → value for the summary table (numbers, strings, or
      JSON-like values printed as JSON); ``summary["name"]``, when given,
      goes into the title.
    - ``pairs``: one :class:`PairReport` per pair of neighbouring keys: the
      "Between keys" section and ``DIR/report/<a>__<b>_{between,flicker}.png``.
    - ``loo``: leave-one-key-out rows (``key``, ``iou``, ``accuracy``, and
      optionally ``fit_iou``, ``edits``, ``seconds``): the "Leave one key out" table.
    - ``between_note``: shown under "Between keys" when there are no pairs (why).
    - ``viewer``: a ``shadingrig view`` page (``fit._report_viewer.report_viewer``): the live rig, in a frame
      beside the keyframes, with a button on each key's section that takes it to that key.
    - ``cards``: one :class:`fit._cards.EditCard` per edit: the "Edits" section and
      ``DIR/report/edit_<name>.png`` (``None``: no such section).

    **Returns:** the path of ``report.html``.

    Every file is written atomically (the PNGs first, then the page). Key
    names are made safe for file names (characters other than letters,
    digits, ``_ . -`` become ``_``).
    """
    out = Path(out_dir)
    img_dir = out / "report"
    # the PNGs first, so a page on disk never names an image that is not there yet
    key_files = [_write_images(img_dir, stem, key_images(k)) for k, stem in zip(keys, _file_stems([k.name for k in keys]))]
    pair_files = [_write_images(img_dir, stem, pair_images(p))
                  for p, stem in zip(pairs, _file_stems([pair_stem(p) for p in pairs]))]
    edits_html = "" if cards is None else _write_cards(img_dir, cards)
    title = "shadingrig fit report" + (f": {summary['name']}" if summary.get("name") else "")
    page = render_report_html(keys, summary, [png for png, _ in key_files], [size for _, size in key_files], title,
                              pairs, [png for png, _ in pair_files], [size for _, size in pair_files], loo,
                              between_note, edits_html)
    if viewer is not None:
        from ._report_viewer import live_section

        page = page.replace("</body></html>", live_section(viewer, [k.name for k in keys]) + "</body></html>", 1)
    return write_text_atomic(out / "report.html", page)


def _write_images(img_dir: Path, stem: str, images: Mapping[str, UInt8[np.ndarray, "h w 4"]]
                  ) -> tuple[dict[str, bytes], dict[str, tuple[int, int]]]:
    """Write each image as ``img_dir/<stem>_<kind>.png``; return the PNG bytes and ``(width, height)`` by kind."""
    pngs = {kind: png_bytes(a) for kind, a in images.items()}
    for kind, data in pngs.items():
        write_bytes_atomic(img_dir / f"{stem}_{kind}.png", data)
    return pngs, {kind: (a.shape[1], a.shape[0]) for kind, a in images.items()}


def _write_cards(img_dir: Path, cards: Sequence[EditCard]) -> str:
    """Write each card's image to ``img_dir/edit_<name>.png`` and return the "Edits" section's HTML."""
    stems = _file_stems([card_stem(c.name) for c in cards])
    pngs, sizes = [], []
    for c, stem in zip(cards, stems):
        a = card_image(c)
        data = png_bytes(a)
        write_bytes_atomic(img_dir / f"{stem}.png", data)
        pngs.append(data)
        sizes.append((a.shape[1], a.shape[0]))
    return cards_html(cards, stems, pngs, sizes)
