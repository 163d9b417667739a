"""The HTML report: self-contained, parseable, one data-URI image per image, metrics shown, PNGs beside it."""

from __future__ import annotations

import base64
import io
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shadingrig.fit import key_metrics
from shadingrig.fit._report import (
    DIFF_COLOURS,
    TONE_COLOURS,
    KeyReport,
    diff_rgba,
    display_scale,
    draw_locators,
    format_metric,
    tone_image_rgba,
    write_report,
)

H, W = 40, 48


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.imgs: list[dict[str, str]] = []
        self.external: list[str] = []
        self.text: list[str] = []
        self.stack: list[str] = []
        self.void = {"img", "meta", "br", "hr", "link", "input"}

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "img":
            self.imgs.append(a)
        if tag in ("script", "link", "iframe", "object", "embed"):
            self.external.append(tag)
        for key in ("src", "href"):
            v = a.get(key) or ""
            if v and not (v.startswith("data:") or v.startswith("#")):
                self.external.append(v)
        if tag not in self.void:
            self.stack.append(tag)

    def handle_endtag(self, tag):
        assert self.stack and self.stack[-1] == tag, (tag, self.stack[-5:])
        self.stack.pop()

    def handle_data(self, data):
        self.text.append(data)


def _disc(cx: float, cy: float, r: float) -> np.ndarray:
    y, x = np.mgrid[:H, :W] + 0.5
    return (x - cx) ** 2 + (y - cy) ** 2 <= r * r


def _key(name: str, shift: float = 0.0, locators=None) -> KeyReport:
    mesh = _disc(24, 20, 16)
    plain = np.where(mesh, 1, -1).astype(np.int8)
    plain[mesh & (np.mgrid[:H, :W][1] > 30)] = 0
    target = plain.copy()
    target[_disc(18, 18, 6) & mesh] = 0
    target[:8, :] = np.where(mesh[:8, :], -1, target[:8, :])
    fitted = plain.copy()
    fitted[_disc(18 + shift, 18, 6) & mesh] = 0
    care = (target >= 0) & mesh
    locs = locators if locators is not None else [("shadow_a", (18.0 + shift, 18.0), -1.0), ("rim", (40.0, 10.0), 1.0), ("back", None, 1.0), ("far", (500.0, -3.0), -0.5)]
    return KeyReport(
        name=name, light=np.array([0.0, 0.6, 0.8]), target=target, fitted=fitted, plain=plain, mesh_mask=mesh, care=care,
        locators=locs, metrics=key_metrics(fitted, target, care, mesh), iterations=17, time=2.345, status="converged",
    )


def test_report_files_and_page(tmp_path: Path):
    keys = [_key("key_left", 2.0), _key("key top/2", 5.0)]
    summary = {"name": "disc job", "mean_iou": 0.8123, "rig": "out/rig.json", "options": {"max_edits": 4}}
    path = write_report(tmp_path / "out", keys, summary)
    assert path == tmp_path / "out" / "report.html"
    page = path.read_text(encoding="utf-8")

    parser = _Page()
    parser.feed(page)
    parser.close()
    assert parser.stack == []  # every element closed
    assert parser.external == []  # nothing outside the file: no scripts, links, remote images
    # One data-URI image per image: four per key, each a PNG that opens.
    assert len(parser.imgs) == 4 * len(keys)
    for img in parser.imgs:
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        png = Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        assert png.format == "PNG" and png.mode == "RGBA"
        assert (int(img["width"]), int(img["height"])) == png.size
    text = " ".join(parser.text)
    for k in keys:
        for m in ("iou", "accuracy", "boundary_px"):
            assert format_metric(m, k.metrics[m]) in text
    assert format_metric("iou", keys[0].metrics["iou"]) == f"{keys[0].metrics['iou']:.3f}"
    assert "2.3" in text and "17" in text and "converged" in text
    assert "disc job" in text and "0.8123" in text and "out/rig.json" in text and '"max_edits": 4' in text
    assert "Behind the camera (not drawn): back" in text
    assert "shadow_a" in text

    # The same images beside the page, with safe names.
    for stem in ("key_left", "key_top_2"):
        for kind in ("target", "fit", "plain", "diff"):
            p = tmp_path / "out" / "report" / f"{stem}_{kind}.png"
            assert p.exists()
            with Image.open(p) as im:
                s = display_scale(H, W)
                assert im.size == (W * s, H * s)
    # No temporary files left behind by the atomic writes.
    assert not [p for p in (tmp_path / "out").rglob(".*")]


def test_tone_and_diff_colours():
    t = np.array([[-1, 0, 1, 2]], np.int8)
    rgba = tone_image_rgba(t)
    for j, code in enumerate(t[0]):
        assert tuple(rgba[0, j]) == TONE_COLOURS[int(code)]
    big = tone_image_rgba(t, scale=3)
    assert big.shape == (3, 12, 4) and tuple(big[2, 11]) == TONE_COLOURS[2]
    # Not-cared mesh pixels are hatched grey, not transparent.
    hatched = tone_image_rgba(np.array([[-1, 1]], np.int8), mesh_mask=np.array([[True, True]]))
    assert hatched[0, 0, 3] == 255 and hatched[0, 0, 0] == hatched[0, 0, 1] == hatched[0, 0, 2]

    fitted = np.array([[0, 1, 0, 1, 1, 2, 1, -1]], np.int8)
    target = np.array([[0, 1, 1, 0, 2, 1, -1, -1]], np.int8)
    mesh = np.array([[1, 1, 1, 1, 1, 1, 1, 0]], bool)
    d = diff_rgba(fitted, target, target >= 0, mesh)
    assert [tuple(c) for c in d[0, :6]] == [
        DIFF_COLOURS["agree_shadow"],
        DIFF_COLOURS["agree_lit"],
        DIFF_COLOURS["fit_shadow_painted_lit"],
        DIFF_COLOURS["fit_lit_painted_shadow"],
        DIFF_COLOURS["lit_vs_highlight"],
        DIFF_COLOURS["lit_vs_highlight"],
    ]
    assert d[0, 6, 3] == 255 and d[0, 7, 3] == 0  # not cared: hatched; off the mesh: clear


def test_locators_are_drawn_where_they_project():
    base = tone_image_rgba(np.ones((H, W), np.int8), scale=4)
    out = draw_locators(base, [("a", (10.0, 20.0), -1.0), ("hidden", None, 1.0)], 4)
    changed = np.any(out != base, axis=-1)
    ys, xs = np.nonzero(changed)
    assert changed[80, 40 - 6 : 40 + 7].any()  # the circle around (40, 80) in the enlarged image
    assert ys.min() >= 80 - 8 and ys.max() <= 80 + 8 and xs.min() >= 40 - 8
    assert not changed[:60].any() and not changed[100:].any()
    untouched = draw_locators(base, [("hidden", None, 1.0), ("nan", (float("nan"), 1.0), 1.0)], 4)
    np.testing.assert_array_equal(untouched, base)


def test_report_without_locators_or_numbers(tmp_path: Path):
    k = _key("only", 0.0, locators=[])
    k = KeyReport(**{**k.__dict__, "iterations": None, "time": None, "status": ""})
    path = write_report(tmp_path, [k], {})
    parser = _Page()
    parser.feed(path.read_text())
    assert len(parser.imgs) == 4
    assert f"{k.metrics['iou']:.3f}" in " ".join(parser.text)


@pytest.mark.parametrize("size", [(16, 16), (256, 256), (1000, 300), (2000, 2000)])
def test_display_scale(size):
    s = display_scale(*size)
    assert 1 <= s <= 8
    assert s == 1 or max(size) * (s - 1) < 384


def test_report_of_a_real_render(tmp_path: Path):
    """Suzanne's plain toon, a one-edit rig as the fit and a moved edit as the painting."""
    from shadingrig.render import Camera, gbuffer, load_mesh, render_tones
    from shadingrig.render.internal import has_embree
    from shadingrig.rigs import Edit, Key, Rig

    mesh = load_mesh(Path(__file__).resolve().parent.parent / "examples" / "meshes" / "suzanne.obj")
    cam = Camera.framing(mesh, 64, 56)
    light = np.array([-0.6, 0.4, 0.7]) / np.linalg.norm([-0.6, 0.4, 0.7])
    g = gbuffer(mesh, cam, "embree" if has_embree else "mitsuba")
    c, d = np.asarray(mesh.centre), mesh.diagonal
    pe = c + np.array([-0.15, 0.12, 0.45]) * d

    def rig_at(p):
        key = Key(light=tuple(light), position=tuple(p), gain=-1.5, size=0.12, radius=d)
        return Rig(edits=(Edit("cheek", (key,)),), pivot=tuple(c))

    plain = render_tones(Rig(edits=(), pivot=tuple(c)), g, light, cam)
    fitted = render_tones(rig_at(pe), g, light, cam)
    target = render_tones(rig_at(pe + [0.05 * d, 0, 0]), g, light, cam).astype(np.int8)
    care = (target >= 0) & g.mask
    (xy,), _ = cam.project(pe[None])
    key = KeyReport("key_left", light, target, fitted, plain, g.mask, care, [("cheek", (float(xy[0]), float(xy[1])), -1.5)],
                    key_metrics(fitted, target, care, g.mask), 12, 1.5, "converged")
    assert (fitted[g.mask] == 0).sum() > (plain[g.mask] == 0).sum()  # the edit adds shadow
    write_report(tmp_path, [key], {"name": "suzanne"})
    with Image.open(tmp_path / "report" / "key_left_fit.png") as im:
        a = np.asarray(im)
    s = display_scale(56, 64)
    x, y = int(xy[0] * s), int(xy[1] * s)
    patch = a[max(y - 8, 0) : y + 9, max(x - 8, 0) : x + 9, :3].reshape(-1, 3)
    assert any(tuple(p) not in {c[:3] for c in TONE_COLOURS.values()} for p in patch)  # the locator is drawn there


# ------------------------------------------------------------------ between keys
from shadingrig.fit._report import (  # noqa: E402
    FLICKER_COLOUR,
    PairReport,
    flagged,
    flicker_image,
    fraction_text,
    strip_image,
    strip_layout,
    strip_scale,
)


def _pair(a: str, b: str, stability: float = 0.0125, plain_stability: float = 0.0) -> PairReport:
    """A pair on the disc: the rig's shadow patch slides across the five lights, the plain toon's edge too."""
    mesh = _disc(24, 20, 16)
    j = np.mgrid[:H, :W][1]
    ts = np.arange(1, 6) / 6
    rig, plain = [], []
    for t in ts:
        p = np.where(mesh, 1, -1).astype(np.int8)
        p[mesh & (j > 30 - 8 * t)] = 0
        plain.append(p)
        r = p.copy()
        r[_disc(14 + 20 * t, 18, 5) & mesh] = 0
        rig.append(r)
    painted_a = np.where(mesh, 1, -1).astype(np.int8)
    painted_a[_disc(14, 18, 5) & mesh] = 0
    painted_a[:6] = -1  # not painted there: hatched
    painted_b = np.where(mesh, 1, -1).astype(np.int8)
    painted_b[_disc(34, 18, 5) & mesh] = 0
    fl = _disc(24, 18, 3) & mesh
    return PairReport(
        a=a, b=b, camera=a, angle_deg=41.5, ts=ts, rig=np.array(rig), plain=np.array(plain),
        ends=(painted_a, painted_b, plain[0], plain[-1]), end_labels=(f"{a} painted", f"{b} painted"),
        ends_painted=(True, True), mesh_mask=mesh, sweep_lights=17, stability=stability,
        plain_stability=plain_stability, flicker=fl, middle=rig[2], halfway_light=np.array([0.0, 0.6, 0.8]),
    )


def _cell_centre(pair: PairReport, column: int, row: int, i: int, j: int) -> tuple[int, int]:
    """Strip pixel (y, x) of image pixel (i, j) in a cell (column 0 key A, 1..T the sweep, T+1 key B; row 0 rig, 1 plain)."""
    lay = strip_layout(pair)
    s = lay["scale"]
    return lay["y"][row] + i * s + s // 2, lay["x"][column] + j * s + s // 2


def test_strip_shows_the_rig_above_the_plain_toon_with_the_paintings_at_the_ends():
    pair = _pair("key_a", "key_b")
    strip = strip_image(pair)
    lay = strip_layout(pair)
    s = strip_scale(H, W)
    assert s == 4 and strip.shape == (lay["size"][1], lay["size"][0], 4)
    assert strip.shape[1] >= 7 * W * s and strip.shape[0] >= 2 * H * s
    assert np.all(strip[..., 3] == 255)  # opaque: reads on its own
    mesh = pair.mesh_mask
    for c, t in enumerate(pair.ts, start=1):
        for row, stack in ((0, pair.rig), (1, pair.plain)):
            img = stack[c - 1]
            for i, j in ((18, 14 + int(20 * t)), (30, 40), (18, 24)):
                if mesh[i, j]:
                    y, x = _cell_centre(pair, c, row, i, j)
                    assert tuple(strip[y, x]) == TONE_COLOURS[int(img[i, j])], (c, row, i, j)
    # the ends: key A's painting (its unpainted rows hatched), key B's painting, the plain toon at the keys
    y, x = _cell_centre(pair, 0, 0, 18, 14)
    assert tuple(strip[y, x]) == TONE_COLOURS[0]
    y, x = _cell_centre(pair, 0, 0, 5, 24)
    assert tuple(strip[y, x])[:3] not in {c[:3] for c in TONE_COLOURS.values()}  # hatched, not a tone
    y, x = _cell_centre(pair, 6, 0, 18, 34)
    assert tuple(strip[y, x]) == TONE_COLOURS[0]
    y, x = _cell_centre(pair, 6, 1, 18, 34)
    assert tuple(strip[y, x]) == TONE_COLOURS[int(pair.ends[3][18, 34])]


def test_flicker_image_marks_the_flickering_pixels():
    pair = _pair("a", "b")
    img = flicker_image(pair)
    s = strip_scale(H, W)
    assert img.shape == (H * s, W * s, 4)
    red = np.all(img == FLICKER_COLOUR, axis=-1)
    np.testing.assert_array_equal(red, np.repeat(np.repeat(pair.flicker, s, 0), s, 1))
    assert img[0, 0, 3] == 0  # off the mesh: clear


def test_fraction_text_and_flag():
    assert [fraction_text(t) for t in np.arange(1, 6) / 6] == ["1/6", "1/3", "1/2", "2/3", "5/6"]
    assert fraction_text(0.0) == "0" and fraction_text(1.0) == "1" and fraction_text(0.3721) == "0.37"
    assert flagged(0.02, 0.0) and not flagged(0.003, 0.0) and not flagged(0.02, 0.019)


def test_report_shows_every_pair_and_the_leave_one_out_table(tmp_path: Path):
    keys = [_key("key_a"), _key("key_b", 1.0), _key("key_c", 2.0)]
    pairs = [_pair("key_a", "key_b", 0.0125, 0.0), _pair("key_a", "key_c", 0.0, 0.0), _pair("key_b", "key_c", 0.001, 0.0)]
    loo = [{"key": k, "iou": iou, "accuracy": 0.9, "fit_iou": 0.95, "edits": 2, "seconds": 1.25}
           for k, iou in (("key_a", 0.5123), ("key_b", 0.7341), ("key_c", 0.8456))]
    path = write_report(tmp_path / "out", keys, {"name": "three"}, pairs=pairs, loo=loo)
    page = path.read_text(encoding="utf-8")
    parser = _Page()
    parser.feed(page)
    parser.close()
    assert parser.stack == [] and parser.external == []
    assert len(parser.imgs) == 4 * len(keys) + 2 * len(pairs)
    strips = [img for img in parser.imgs if "strip" in img.get("class", "")]
    assert len(strips) == len(pairs)
    for img, pair in zip(strips, pairs):
        src = img["src"]
        assert src.startswith("data:image/png;base64,")
        png = Image.open(io.BytesIO(base64.b64decode(src.split(",", 1)[1])))
        assert png.format == "PNG"
        lay = strip_layout(pair)
        assert png.size == lay["size"] == (int(img["width"]), int(img["height"]))
        assert f"{pair.a} → {pair.b}" in img["alt"]
        # the same image beside the page
        with Image.open(tmp_path / "out" / "report" / f"{pair.a}__{pair.b}_between.png") as beside:
            assert beside.size == png.size
            np.testing.assert_array_equal(np.asarray(beside), np.asarray(png.convert("RGBA")))
        assert (tmp_path / "out" / "report" / f"{pair.a}__{pair.b}_flicker.png").is_file()
    text = " ".join(parser.text)
    assert "Between keys" in text and "Leave one key out" in text
    assert "1.25 %" in text and "0.00 %" in text and "0.10 %" in text  # each pair's figures
    assert text.count("[0.0, 0.6, 0.8]") == len(pairs)  # each pair's halfway light, as a keyframe's "light" takes it
    assert "camera of painting key_a, the first painting of key key_a" in text  # which camera, said in the caption
    for k, iou in (("key_a", "0.512"), ("key_b", "0.734"), ("key_c", "0.846")):
        assert k in text and iou in text
    assert page.count('class="num flag"') == 2  # key_a → key_b, in the table and in its section
    assert 'id="pair-key_a__key_b"' in page and 'href="#pair-key_b__key_c"' in page


def test_report_without_pairs_says_why(tmp_path: Path):
    path = write_report(tmp_path, [_key("only")], {}, between_note="One key: there is nothing between keys to show.")
    page = path.read_text()
    assert "nothing between keys" in page and "Leave one key out" not in page
    assert not list((tmp_path / "report").glob("*_between.png"))


def test_between_keys_renders_the_rig_along_the_sweep(tmp_path: Path):
    """A 3-key rig on Suzanne (48²): one pair per neighbouring key; the strip is the rig and the plain toon
    at the slerped lights from key A's camera; key B's painting at the end where B was painted from the same
    camera, the rig at B's light where not; the plain toon is stable; the figures match a sweep done here."""
    from shadingrig.fit._between import between_keys, stability_rows
    from shadingrig.fit import KeySpec, Painting
    from shadingrig.fit.internal import slerp, stability, sweep_ts
    from shadingrig.render import Camera, gbuffer, load_mesh, render_tones
    from shadingrig.rigs import Edit, Key, Rig

    mesh = load_mesh(Path(__file__).resolve().parent.parent / "examples" / "meshes" / "suzanne.obj")
    cam = Camera.framing(mesh, 48, 48)
    other = Camera.framing(mesh, 48, 48, direction=(0.4, 0.2, 1.0))
    c, d = np.asarray(mesh.centre), mesh.diagonal
    lights = list(slerp(np.array([-0.6, 0.4, 0.7]), np.array([0.6, 0.4, 0.7]), np.array([0.0, 0.5, 1.0])))
    pe = tuple(c + np.array([-0.15, 0.12, 0.45]) * d)
    edit = Edit("cheek", tuple(Key(light=tuple(L), position=pe, gain=g, size=0.12, radius=d)
                                for L, g in zip(lights, (-1.5, 1.5, -1.5))))
    rig = Rig(edits=(edit,), pivot=tuple(c))
    g = gbuffer(mesh, cam)
    paint = [np.where(g.mask, render_tones(rig, g, L, cam), -1).astype(np.int8) for L in lights]
    keys = [KeySpec("k0", lights[0], (Painting("k0", cam, paint[0]),)),
            KeySpec("k1", lights[1], (Painting("k1", cam, paint[1]),)),
            KeySpec("k2", lights[2], (Painting("k2", other, np.zeros((48, 48), np.int8)),))]
    pairs = between_keys(rig, mesh, keys)
    assert [(p.a, p.b) for p in pairs] == [("k0", "k1"), ("k1", "k2")]  # on one great circle: no k0 → k2
    p01, p12 = pairs
    assert p01.camera == "k0" and p12.camera == "k1"
    ts = sweep_ts(5)
    np.testing.assert_allclose(p01.ts, ts)
    for t, r, pl in zip(ts, p01.rig, p01.plain):
        L = slerp(lights[0], lights[1], t)
        np.testing.assert_array_equal(r, render_tones(rig, g, L, cam))
        np.testing.assert_array_equal(pl, render_tones(rig.replace(edits=()), g, L, cam))
    np.testing.assert_array_equal(p01.ends[0], paint[0])
    np.testing.assert_array_equal(p01.ends[1], paint[1])
    assert p01.ends_painted == (True, True)
    assert p12.ends_painted == (True, False) and "another camera" in p12.end_labels[1]  # k2 painted elsewhere
    np.testing.assert_array_equal(p12.ends[1], render_tones(rig, g, lights[2], cam))
    sweep = slerp(lights[0], lights[1], sweep_ts(17, include_ends=True))
    assert p01.stability == stability(np.array([render_tones(rig, g, L, cam) for L in sweep]))
    assert p01.plain_stability == 0.0 and p12.plain_stability == 0.0
    assert p01.sweep_lights == 17
    assert p01.angle_deg == pytest.approx(np.degrees(np.arccos(lights[0] @ lights[1])))
    # the light halfway: on the great circle through the pair's two lights, as far from each
    for p, (la, lb) in ((p01, (lights[0], lights[1])), (p12, (lights[1], lights[2]))):
        h = p.halfway_light
        assert np.linalg.norm(h) == pytest.approx(1.0)
        assert np.degrees(np.arccos(np.clip(h @ la, -1, 1))) == pytest.approx(p.angle_deg / 2, abs=1e-6)
        assert np.degrees(np.arccos(np.clip(h @ lb, -1, 1))) == pytest.approx(p.angle_deg / 2, abs=1e-6)
        assert abs(np.linalg.det(np.stack([la, lb, h]))) < 1e-9
    rows = stability_rows(pairs)
    assert [(r["a"], r["b"], r["lights"]) for r in rows] == [("k0", "k1", 17), ("k1", "k2", 17)]
    np.testing.assert_allclose(rows[1]["halfway_light"], p12.halfway_light, atol=5e-5)
    assert rows[0]["rig"] == pytest.approx(p01.stability, abs=1e-6)
    # a rig driven by frame has nothing between light keys; one key has no pairs
    assert between_keys(rig.replace(drive="frame"), mesh, keys) == []
    assert between_keys(rig, mesh, keys[:1]) == []


# ------------------------------------------------------------------ issue 11: edits a TD can read
from shadingrig.fit._cards import (  # noqa: E402
    CHANGE_COLOURS,
    REGION_OUTLINE,
    EditCard,
    EditView,
    card_layout,
    card_image,
    painted_regions,
    served_regions,
)
from shadingrig.fit._report import (  # noqa: E402
    MISFIT_COLOUR,
    STATUS_TEXT,
    circle_misfits,
    enlarge,
    locator_label_boxes,
    misfits,
)


def test_misfits_are_found_and_circled_but_edge_seams_are_not():
    k = _key("k", shift=0.0)
    assert misfits(k.fitted, k.target, k.care, k.mesh_mask) == []  # fit == painting
    fitted = k.target.copy()
    fitted[_disc(24, 28, 3.2) & k.mesh_mask] = 0  # a painted-lit blob the fit calls shadow
    seam = np.zeros_like(k.mesh_mask)
    seam[24:36, 12] = True  # a one-pixel seam, the kind a boundary shift leaves
    fitted[seam & k.care] = 1 - np.clip(fitted[seam & k.care], 0, 1)
    found = misfits(fitted, k.target, k.care, k.mesh_mask)
    assert len(found) == 1
    m = found[0]
    assert m.kind == "fit_shadow_painted_lit" and abs(m.centre[0] - 24) < 0.6 and abs(m.centre[1] - 28) < 0.6
    assert m.pixels == int(np.count_nonzero(_disc(24, 28, 3.2) & (k.target == 1)))
    s = display_scale(H, W)
    ringed = circle_misfits(diff_rgba(fitted, k.target, k.care, k.mesh_mask, s), found, s)
    yellow = np.all(ringed == MISFIT_COLOUR, axis=-1)
    ys, xs = np.nonzero(yellow)
    d = np.hypot(xs + 0.5 - 24 * s, ys + 0.5 - 28 * s)
    ring = d[d > 0.5 * m.radius * s]  # the ring, not its number
    assert len(ring) > 50 and np.all(np.abs(ring - m.radius * s) < 4)  # a circle of the misfit's radius
    assert not yellow[:, : 12 * s + s].any()  # nothing around the seam


def test_locator_labels_never_cover_each_other():
    locs = [(f"shadow_upper_left_front_{i}", (500.0 + i, 10.0 + 0.2 * i), -1.0) for i in range(6)]
    locs += [("light_front", (24.0, 20.0), 1.0), ("light_front_2", (24.5, 20.5), 1.0)]
    s = display_scale(H, W)
    size = (W * s, H * s)
    boxes = [b for _, b in locator_label_boxes(size, locs, s)]
    assert len(boxes) == len(locs)
    for i, (a0, b0, a1, b1) in enumerate(boxes):
        assert 0 <= a0 and 0 <= b0 and a1 <= size[0] and b1 <= size[1]
        for c0, d0, c1, d1 in boxes[i + 1:]:
            assert a1 <= c0 or c1 <= a0 or b1 <= d0 or d1 <= b0, "two labels overlap"
    # and what is drawn is there: every label's box holds text pixels of its colour
    out = draw_locators(tone_image_rgba(np.ones((H, W), np.int8), scale=s), locs, s)
    for (_, _, g), (x0, y0, x1, y1) in zip(locs, boxes):
        colour = np.array((255, 190, 0) if g > 0 else (0, 200, 255))
        patch = out[int(y0):int(y1), int(x0):int(x1), :3].astype(int)
        assert (np.abs(patch - colour).sum(axis=-1) < 90).sum() > 60  # antialiased text of the label's colour


def test_every_status_says_what_it_means_and_whether_to_worry(tmp_path: Path):
    keys = [_key("a"), KeyReport(**{**_key("b").__dict__, "status": "max steps"})]
    page = write_report(tmp_path, keys, {}).read_text()
    parser = _Page()
    parser.feed(page)
    text = " ".join(parser.text)
    for status, (means, worry) in STATUS_TEXT.items():
        assert f"{means}: {worry}." in text
    assert "worry only if" in STATUS_TEXT["max steps"][1] and "nothing to worry" in STATUS_TEXT["converged"][1]
    assert 'title="at least one stage of the solve used its whole step budget' in page


def _card() -> EditCard:
    k = _key("key_left")
    without = k.plain
    with_ = k.fitted  # the fit's disc of shadow is this edit's doing
    regions = painted_regions("key_left", k.target, k.plain, k.care)
    view = EditView("key_left", without, with_, regions, served_regions(without, with_, regions), (18.0, 18.0))
    far = EditView("key_top", without, without, regions, (), None)
    keys = ({"light": (0.0, 0.6, 0.8), "position": (0.1, 0.2, 1.5), "gain": -1.25, "size": 0.12, "rotation": 30.0,
             "bend": 0.0, "bulge": 0.1, "anisotropy": 0.2, "sharpness": 0.0, "radius": 2.0, "normal_smoothing": 0.5},)
    return EditCard("shadow_upper_left_front", "shadow", ("upper", "left", "front"), keys, False,
                    "named by the fit from its tone and place", (view, far))


def test_painted_regions_and_what_an_edit_serves():
    k = _key("k")
    regions = painted_regions("k", k.target, k.plain, k.care)
    darker = [r for r in regions if r.sign < 0]
    assert [r.index for r in regions] == list(range(1, len(regions) + 1))
    assert len(darker) == 1 and np.array_equal(darker[0].mask, k.care & (k.target < k.plain))
    served = served_regions(k.plain, k.fitted, regions)
    assert [(r.index, share) for r, share in served] == [(darker[0].index, 1.0)]
    assert served_regions(k.plain, k.plain, regions) == ()
    assert served_regions(k.fitted, k.plain, regions) == ()  # lightening a region painted darker serves nothing


def test_card_image_rows_show_the_edit_without_with_and_what_it_changes():
    card = _card()
    img = card_image(card)
    lay = card_layout(card)
    s = lay["scale"]
    cw, ch = lay["cell"]
    assert img.shape[:2] == (lay["size"][1], lay["size"][0]) and len(lay["x"]) == 2 and len(lay["y"]) == 3
    x0, (y_without, y_with, y_change) = lay["x"][0], lay["y"]
    v = card.views[0]
    darker = enlarge(v.with_ < v.without, s)
    change = img[y_change:y_change + ch, x0:x0 + cw]
    cyan = np.all(change == CHANGE_COLOURS[-1], axis=-1)
    magenta = np.all(change == REGION_OUTLINE, axis=-1)
    assert cyan.any() and np.all(darker[cyan]) and not np.all(change == CHANGE_COLOURS[1], axis=-1).any()
    region = enlarge(v.served[0][0].mask, s)
    assert magenta.sum() > 20 and np.all(region[magenta])  # the served region's outline, inside the region
    without = img[y_without:y_without + ch, x0:x0 + cw]
    np.testing.assert_array_equal(np.all(without[..., :3] == TONE_COLOURS[0][:3], axis=-1), enlarge(v.without == 0, s))
    # the second painting: the edit changes nothing there, so its change cell has neither colour
    change2 = img[y_change:y_change + ch, lay["x"][1]:lay["x"][1] + cw]
    assert not np.all(change2 == CHANGE_COLOURS[-1], axis=-1).any()


def test_report_with_cards_embeds_them_and_says_what_each_edit_does(tmp_path: Path):
    card = _card()
    page = write_report(tmp_path, [_key("key_left")], {}, cards=[card]).read_text()
    parser = _Page()
    parser.feed(page)
    parser.close()
    assert parser.stack == [] and parser.external == []
    assert len(parser.imgs) == 4 + 1
    assert (tmp_path / "report" / "edit_shadow_upper_left_front.png").is_file()
    text = " ".join(parser.text)
    assert "Adds shadow, on the upper left front of the character" in text
    r = card.views[0].served[0][0]
    assert f"key_left: region {r.index} (painted darker, {r.pixels} px): makes 100 % of it" in text
    assert "key_top: none of its painted regions" in text
    for value in ("-1.250", "0.120", "30.0", "0.100", "0.200", "(0.100, 0.200, 1.500)"):
        assert value in text
    empty = write_report(tmp_path / "none", [_key("k")], {}, cards=[]).read_text()
    assert "The rig has no edits" in empty


def test_a_hostile_edit_name_is_text_in_the_cards():
    import dataclasses
    import html as html_module

    from shadingrig.fit._cards import cards_html

    name = '</td><script>alert(1)</script><img src=x onerror="y">'
    card = dataclasses.replace(_card(), name=name)
    page = cards_html([card], ["edit_x"], [b"\x89PNG"], [(8, 8)])
    assert "<script" not in page and "onerror=\"y\"" not in page
    assert page.count(html_module.escape(name)) >= 3  # the table, the heading and the caption: as text
