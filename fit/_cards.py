"""One card per edit in the fit report: what the edit does, where, with which values, for which painted region.

An edit's **contribution** at a painting is the fitted rig's toon against the
same rig with that edit's gain set to 0 at every key (``S = D + Σ_i B_i`` and
``B_i`` is proportional to ``G_i``, MODEL.md, so this is the rig without the
edit and every other edit as fitted). The pixels whose tone differs are the
edit's doing.

A **painted region** is a 4-connected region of cared-for mesh pixels where the
painting differs from the plain toon, split into "painted lighter" and "painted
darker" (``fit._init``'s regions, against the plain toon), numbered per painting
from 1, largest first; regions under ``MIN_REGION_PIXELS`` are left out. An edit
**serves** a region where it moves the region's pixels the painted way (lighter
in a region painted lighter): its share is the fraction of the region's pixels
that it changes that way; regions with a share of ``SERVE_SHARE`` or more are
listed, largest share first.

A card's image, ``edit_<name>.png``, has one column per painting and three rows:
the toon without the edit, with it (its locator drawn), and what it changes
(the toon faded, the pixels it makes lighter amber, darker cyan, the regions
it serves outlined in magenta).
"""

from __future__ import annotations

import html
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from jaxtyping import Bool, Float, Int, UInt8
from scipy import ndimage

from shadingrig.rigs import HIGHLIGHT, PARAMETER, PARAMETERS, Rig

from ._init import disagreement_components
from ._names import edit_tone, gain_sign, place_words, edit_direction

MIN_REGION_PIXELS = 4
"""Painted regions smaller than this many pixels (of the painting's size) are noise: not numbered, not served."""

SERVE_SHARE = 0.1
"""An edit serves a painted region where it changes at least this fraction of the region's pixels the painted way."""

CHANGE_COLOURS: dict[int, tuple[int, int, int, int]] = {1: (255, 176, 0, 255), -1: (0, 170, 235, 255)}
"""The "what it changes" row: pixels the edit makes lighter (amber) and darker (cyan)."""

REGION_OUTLINE: tuple[int, int, int, int] = (230, 0, 200, 255)
"""Outline of the painted regions an edit serves (magenta)."""

TONE_TEXT = {"light": "adds light", "shadow": "adds shadow", "highlight": "adds a highlight"}
"""What each tone word of an edit name does, in words."""


@dataclass(frozen=True, eq=False)
class PaintedRegion:
    """One painted region of one painting: ``sign`` +1 painted lighter than the plain toon, −1 darker."""

    painting: str
    index: int
    sign: int
    mask: Bool[np.ndarray, "H W"]

    @property
    def pixels(self) -> int:
        return int(np.count_nonzero(self.mask))

    def describe(self) -> str:
        return f"{self.painting} region {self.index} (painted {'lighter' if self.sign > 0 else 'darker'}, {self.pixels} px)"


@dataclass(frozen=True, eq=False)
class EditView:
    """One edit at one painting: the toon ``without`` and ``with_`` it (``(H, W)``, −1 off the mesh), the
    painting's ``regions`` and the ``(region, share)`` pairs it serves; ``locator`` in pixels or ``None``."""

    painting: str
    without: Int[np.ndarray, "H W"]
    with_: Int[np.ndarray, "H W"]
    regions: tuple[PaintedRegion, ...]
    served: tuple[tuple[PaintedRegion, float], ...]
    locator: tuple[float, float] | None = None


@dataclass(frozen=True, eq=False)
class EditCard:
    """What the report says of one edit.

    ``tone``: ``light``, ``shadow`` or ``highlight``; ``place``: its place
    words (``fit._names``); ``keys``: per key ``{"light": (3,), param: value}``
    (MODEL.md's parameters); ``locked``: kept from the ``--init`` rig as it was;
    ``origin``: how it got its name (e.g. ``"from the --init rig"``); ``views``: one per painting.
    """

    name: str
    tone: str
    place: tuple[str, ...]
    keys: tuple[Mapping[str, object], ...]
    locked: bool
    origin: str
    views: tuple[EditView, ...]


# --------------------------------------------------------------------------- analysis


def painted_regions(painting: str, labels: Int[np.ndarray, "H W"], plain: Int[np.ndarray, "H W"],
                    care: Bool[np.ndarray, "H W"]) -> tuple[PaintedRegion, ...]:
    """The painting's regions that differ from the plain toon (see the module docstring), largest first."""
    lab = np.asarray(labels)
    pl = np.asarray(plain)
    cared = np.asarray(care, bool) & (lab >= 0) & (pl >= 0)
    found = disagreement_components(lab, pl, cared, MIN_REGION_PIXELS)
    found.sort(key=lambda sm: -int(np.count_nonzero(sm[1])))
    return tuple(PaintedRegion(painting, i + 1, s, m) for i, (s, m) in enumerate(found))


def served_regions(without: Int[np.ndarray, "H W"], with_: Int[np.ndarray, "H W"],
                   regions: Sequence[PaintedRegion]) -> tuple[tuple[PaintedRegion, float], ...]:
    """The regions an edit moves the painted way, with the share of each region's pixels it moves (≥ ``SERVE_SHARE``)."""
    a, b = np.asarray(without), np.asarray(with_)
    out = []
    for r in regions:
        moved = (b > a) if r.sign > 0 else (b < a)
        share = float(np.count_nonzero(moved & r.mask)) / max(r.pixels, 1)
        if share >= SERVE_SHARE:
            out.append((r, share))
    out.sort(key=lambda rs: -rs[1])
    return tuple(out)


def without_edit(rig: Rig, index: int) -> Rig:
    """``rig`` with edit ``index``'s gain 0 at every key (so it adds nothing; the other edits as they are)."""
    e = rig.edits[index]
    gone = e.replace(keys=tuple(k.replace(gain=0.0) for k in e.keys))
    return rig.replace(edits=rig.edits[:index] + (gone,) + rig.edits[index + 1:])


def makes_highlight(views: Sequence[tuple[Int[np.ndarray, "H W"], Int[np.ndarray, "H W"]]]) -> bool:
    """Whether most pixels an edit changes (over ``(without, with)`` pairs) become the highlight band."""
    changed = sum(int(np.count_nonzero(a != b)) for a, b in views)
    high = sum(int(np.count_nonzero((a != b) & (b == HIGHLIGHT))) for a, b in views)
    return changed > 0 and 2 * high > changed


def edit_card(rig: Rig, index: int, views: Sequence[EditView], origin: str) -> EditCard:
    """The card of ``rig.edits[index]`` from its views (one per painting)."""
    e = rig.edits[index]
    highlight = gain_sign(e) > 0 and makes_highlight([(v.without, v.with_) for v in views])
    keys = tuple({"light": tuple(k.light), **k.params()} for k in e.keys)
    return EditCard(name=e.name, tone=edit_tone(e, highlight), place=place_words(edit_direction(e, rig.pivot), rig.up),
                    keys=keys, locked=bool(e.locked), origin=origin, views=tuple(views))


# --------------------------------------------------------------------------- image

_LEFT, _HEAD, _GAP = 64, 18, 4
_BG = (250, 250, 250, 255)
_TEXT = (40, 40, 40, 255)
CARD_ROWS = ("without", "with", "changes")
"""The rows of a card image, top to bottom."""


def card_layout(card: EditCard) -> dict[str, object]:
    """Where a card image's cells go: ``scale``, ``cell`` (w, h), ``size`` (w, h), the columns' ``x`` and the rows' ``y``."""
    from ._report import strip_scale

    h, w = np.shape(card.views[0].with_) if card.views else (1, 1)
    s = strip_scale(h, w)
    cw, ch = w * s, h * s
    xs = [_LEFT + i * (cw + _GAP) for i in range(len(card.views))]
    ys = [_HEAD + i * (ch + _GAP) for i in range(len(CARD_ROWS))]
    width = (xs[-1] + cw) if xs else _LEFT
    return {"scale": s, "cell": (cw, ch), "size": (width, ys[-1] + ch), "x": xs, "y": ys}


def _outline(mask: Bool[np.ndarray, "h w"]) -> Bool[np.ndarray, "h w"]:
    """The pixels of ``mask`` next to its outside, thickened to 2 pixels."""
    inner = ndimage.binary_erosion(mask, iterations=2, border_value=0)
    return mask & ~inner


def change_rgba(view: EditView, scale: int) -> UInt8[np.ndarray, "h w 4"]:
    """The "what it changes" cell: the toon faded, lighter pixels amber, darker cyan, served regions outlined."""
    from ._report import enlarge, tone_image_rgba

    out = tone_image_rgba(view.with_, scale=scale)
    out[..., :3] = (out[..., :3].astype(np.uint16) + 2 * 255) // 3
    a, b = enlarge(np.asarray(view.without), scale), enlarge(np.asarray(view.with_), scale)
    out[b > a] = CHANGE_COLOURS[1]
    out[b < a] = CHANGE_COLOURS[-1]
    for r, _ in view.served:
        out[_outline(enlarge(r.mask, scale))] = REGION_OUTLINE
    return out


def card_image(card: EditCard) -> UInt8[np.ndarray, "h w 4"]:
    """The card's image: per painting (columns) the toon without the edit, with it, and what it changes (rows)."""
    from PIL import Image, ImageDraw

    from ._report import _checker, _fit_text, _font, draw_locators, tone_image_rgba

    lay = card_layout(card)
    s = int(lay["scale"])  # type: ignore[arg-type]
    cw, ch = lay["cell"]  # type: ignore[misc]
    width, height = lay["size"]  # type: ignore[misc]
    canvas = np.empty((height, width, 4), np.uint8)
    canvas[:] = _BG
    checker = _checker(ch, cw)
    sign = -1.0 if card.tone == "shadow" else 1.0
    for x, v in zip(lay["x"], card.views):  # type: ignore[call-overload]
        with_ = tone_image_rgba(v.with_, scale=s)
        with_ = draw_locators(with_, [(card.name, v.locator, sign)], s, labels=False)
        cells = (tone_image_rgba(v.without, scale=s), with_, change_rgba(v, s))
        for y, rgba in zip(lay["y"], cells):  # type: ignore[call-overload]
            canvas[y:y + ch, x:x + cw] = np.where(rgba[..., 3:4] == 0, checker, rgba)
    img = Image.fromarray(canvas, "RGBA")
    draw = ImageDraw.Draw(img)
    font = _font(12)
    for x, v in zip(lay["x"], card.views):  # type: ignore[call-overload]
        t = _fit_text(draw, v.painting, cw - 2, font)
        draw.text((x + (cw - draw.textlength(t, font=font)) / 2, 2), t, fill=_TEXT, font=font)
    for y, text in zip(lay["y"], CARD_ROWS):  # type: ignore[call-overload]
        draw.text((4, y + ch / 2 - 7), text, fill=_TEXT, font=font)
    return np.asarray(img)


# --------------------------------------------------------------------------- page

CARD_CSS = """
section.edit{background:#fff;border:1px solid #ddd;border-radius:6px;padding:12px 16px;margin:16px 0}
section.edit .what{font-size:15px;margin:2px 0 6px} img.card{image-rendering:pixelated;display:block;max-width:100%;height:auto;border:1px solid #bbb}
table.params td{text-align:right;font-variant-numeric:tabular-nums}
"""
"""The cards' CSS, added to the page's."""

PARAM_COLUMNS: dict[str, tuple[str, str]] = {p.name: (p.heading, p.fmt) for p in PARAMETERS if p.width == 1}
"""The scalar parameter columns of a card's table (the parameter table's order), with their heading and format;
the key light and the position come first."""


def card_stem(name: str) -> str:
    """An edit's file stem: ``edit_<name>`` made safe."""
    from ._report import _safe

    return "edit_" + _safe(name)


def _what(card: EditCard) -> str:
    place = " ".join(card.place)
    how = "locked: kept as the --init rig had it" if card.locked else "fitted"
    return f"{TONE_TEXT[card.tone].capitalize()}, on the {place} of the character ({how}; {card.origin})."


def _serves_html(card: EditCard) -> str:
    e = html.escape
    items = []
    for v in card.views:
        if v.served:
            what = "; ".join(f"region {r.index} (painted {'lighter' if r.sign > 0 else 'darker'}, {r.pixels} px): "
                             f"makes {100 * share:.0f} % of it" for r, share in v.served)
        elif v.regions:
            what = "none of its painted regions (it shapes the toon there, or fades)"
        else:
            what = "nothing painted there differs from the plain toon"
        items.append(f"<li>{e(v.painting)}: {e(what)}</li>")
    return f"<p>Serves (outlined in magenta in the bottom row):</p><ul>{''.join(items)}</ul>"


def _params_table(card: EditCard) -> str:
    e = html.escape
    position = PARAMETER["position"]
    head = f"<th>key light</th><th>{e(position.heading)}</th>" + "".join(f"<th>{e(lab)}</th>" for lab, _ in PARAM_COLUMNS.values())
    rows = []
    for k in card.keys:
        light = "[" + ", ".join(f"{float(c):.3f}" for c in k["light"]) + "]"  # type: ignore[union-attr]
        pos = "(" + ", ".join(format(float(c), position.fmt) for c in k["position"]) + ")"  # type: ignore[union-attr]
        cells = "".join(f"<td>{e(format(float(k[p]), f))}</td>" for p, (_, f) in PARAM_COLUMNS.items())  # type: ignore[arg-type]
        rows.append(f"<tr><td>{e(light)}</td><td>{e(pos)}</td>{cells}</tr>")
    return f'<table class="params"><thead><tr>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'


def card_section(card: EditCard, stem: str, png: bytes, size: tuple[int, int]) -> str:
    """One card as HTML (its image a data URI)."""
    from ._report import _data_uri

    e = html.escape
    w, h = size
    fig = (f'<figure><img class="card" src="{_data_uri(png)}" width="{w}" height="{h}" alt="{e(card.name)}: the toon '
           f'without the edit, with it, and what it changes"><figcaption>Per painting: the toon without {e(card.name)} '
           "(every other edit as fitted), with it (its locator drawn), and what it changes (amber: made lighter, "
           "cyan: made darker; magenta outline: the painted regions it serves).</figcaption></figure>")
    return (f'<section class="edit" id="{e(stem)}"><h3>{e(card.name)}</h3><p class="what">{e(_what(card))}</p>'
            f"{_serves_html(card)}{fig}<p>Its values at each key (MODEL.md's parameters):</p>{_params_table(card)}</section>")


def cards_html(cards: Sequence[EditCard], stems: Sequence[str], pngs: Sequence[bytes],
               sizes: Sequence[tuple[int, int]]) -> str:
    """The report's "Edits" section: a table of the edits, then one card each."""
    e = html.escape
    if not cards:
        return "<h2>Edits</h2>\n<p>The rig has no edits: the plain toon is what it plays.</p>\n"
    rows = []
    for c, stem in zip(cards, stems):
        served = sum(len(v.served) for v in c.views)
        rows.append(f'<tr><td><a href="#{e(stem)}">{e(c.name)}</a></td><td>{e(TONE_TEXT[c.tone])}</td>'
                    f'<td>{e(" ".join(c.place))}</td><td class="num">{served}</td>'
                    f'<td>{"locked" if c.locked else "fitted"}</td></tr>')
    table = ("<table><thead><tr><th>edit</th><th>does</th><th>where on the character</th>"
             f"<th>painted regions served</th><th></th></tr></thead><tbody>{''.join(rows)}</tbody></table>")
    intro = ("<p>One card per edit. Names are <code>&lt;tone&gt;_&lt;place&gt;</code>: the place is the direction from the "
             "rig's pivot to the locator in the character's frame (upper/lower, its own left/right, front/back; see "
             "docs/report.md); a job's <code>\"fit\": {\"names\": {...}}</code> renames them.</p>")
    body = "".join(card_section(c, s, p, z) for c, s, p, z in zip(cards, stems, pngs, sizes))
    return f"<h2>Edits</h2>\n{intro}\n{table}\n{body}\n"


# --------------------------------------------------------------------------- from a fitted rig


@dataclass(frozen=True, eq=False)
class Shot:
    """One painting as the cards need it: its G-buffer ``gbuffer``, ``light``, ``camera``, painted ``labels`` and
    ``care`` (``(H, W)``), and ``plain``, the plain toon there (outlines off)."""

    painting: str
    gbuffer: object
    light: Float[np.ndarray, "3"]
    camera: object
    labels: Int[np.ndarray, "H W"]
    care: Bool[np.ndarray, "H W"]
    plain: Int[np.ndarray, "H W"]


def locator_xy(edit, rig: Rig, light: Float[np.ndarray, "3"], camera) -> tuple[tuple[float, float] | None, float]:
    """Where the edit's locator projects at ``light`` (pixels; ``None`` behind the camera) and its gain's sign there."""
    from shadingrig.rigs import edit_at_light

    p = edit_at_light(edit, light, rig)
    xy, depth = camera.project(np.asarray(p["position"])[None])
    ok = bool(np.all(np.isfinite(xy))) and float(depth[0]) > 0
    return ((float(xy[0, 0]), float(xy[0, 1])) if ok else None), float(np.sign(float(p["gain"])))


def _tones(rig: Rig, shot: Shot) -> Int[np.ndarray, "H W"]:
    from shadingrig.render import render_tones

    return render_tones(rig.replace(toon=rig.toon.replace(outline_threshold=None)), shot.gbuffer, shot.light, shot.camera)


def describe_edits(rig: Rig, shots: Sequence[Shot], keep: Sequence[str] = (),
                   names: Mapping[str, str] | None = None) -> tuple[Rig, list[EditCard], list[str]]:
    """Name the fitted rig's edits (``fit._names.name_edits``) and make one card per edit.

    ``keep``: the names that stay (an ``--init`` rig's edits); ``names``: the job's renaming map.
    **Returns:** ``(renamed rig, cards in rig order, warnings)``.
    """
    from ._names import name_edits

    withs = [_tones(rig, s) for s in shots]
    regions = [painted_regions(s.painting, s.labels, s.plain, s.care) for s in shots]
    without = [[_tones(without_edit(rig, i), s) for s in shots] for i in range(len(rig.edits))]
    highlights = [e.name for i, e in enumerate(rig.edits)
                  if gain_sign(e) > 0 and makes_highlight(list(zip(without[i], withs)))]
    auto, _, _ = name_edits(rig, keep, highlights)
    named, _, warnings = name_edits(rig, keep, highlights, names)
    cards = []
    for i, (a, e) in enumerate(zip(auto.edits, named.edits)):
        if e.name in keep and rig.edits[i].name == e.name:
            origin = "its name from the --init rig"
        elif e.name != a.name:
            origin = f"renamed by the job's names; the fit called it {a.name}"
        else:
            origin = "named by the fit from its tone and place"
        views = []
        for s, w, wo, regs in zip(shots, withs, without[i], regions):
            xy, _ = locator_xy(e, named, s.light, s.camera)
            views.append(EditView(s.painting, wo, w, regs, served_regions(wo, w, regs), xy))
        cards.append(edit_card(named, i, views, origin))
    return named, cards, warnings


def card_record(card: EditCard) -> dict[str, object]:
    """A card as ``summary.json`` holds it: ``name``, ``tone``, ``place``, ``locked``, ``serves`` (painting, region, share)."""
    return {
        "name": card.name,
        "tone": card.tone,
        "place": " ".join(card.place),
        "locked": card.locked,
        "serves": [{"painting": v.painting, "region": r.index, "painted": "lighter" if r.sign > 0 else "darker",
                    "pixels": r.pixels, "share": round(share, 4)} for v in card.views for r, share in v.served],
    }
