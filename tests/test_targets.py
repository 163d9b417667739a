"""Painted targets: every PNG flavour, grey thresholds, alpha, palettes, sizes, errors, round trips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from shadingrig.fit._targets import (
    TEMPLATE_GREYS,
    check_target,
    label_rgba,
    labels_from_rgb,
    read_target,
    write_labels_png,
)
from shadingrig.rigs import ShadingRigError

# One row of greys (0-255) and the tone each must read as, for 2 and 3 tones.
GREYS = np.array([0, 60, 84, 85, 126, 127, 128, 129, 169, 170, 171, 200, 255], dtype=np.uint8)


def _expected(grey: np.ndarray, tones: int) -> np.ndarray:
    g = grey.astype(np.float64) / 255.0
    if tones == 2:
        return (g >= 0.5).astype(np.int8)
    return ((g >= 1 / 3).astype(np.int8) + (g >= 2 / 3).astype(np.int8)).astype(np.int8)


def _grey_image(h: int = 3) -> np.ndarray:
    return np.repeat(GREYS[None, :], h, axis=0)


@pytest.mark.parametrize("tones", [2, 3])
@pytest.mark.parametrize("mode", ["L", "LA", "RGB", "RGBA", "P", "PA"])
def test_grey_levels_in_every_8bit_mode(tmp_path: Path, mode: str, tones: int):
    g = _grey_image()
    rgba = np.stack([g, g, g, np.full_like(g, 255)], axis=-1)
    rgba[0, 0, 3] = 0      # transparent: not cared
    rgba[1, 1, 3] = 127    # alpha < 0.5: not cared
    rgba[1, 2, 3] = 128    # alpha ≥ 0.5: cared
    img = Image.fromarray(rgba, "RGBA")
    if mode == "L":
        img = img.convert("L")
    elif mode == "RGB":
        img = img.convert("RGB")
    elif mode == "LA":
        img = img.convert("LA")
    elif mode == "P":
        # Palette-mode PNG with one fully transparent palette entry (tRNS).
        img = img.convert("RGB").quantize(colors=len(GREYS) + 1, method=Image.Quantize.MEDIANCUT)
    elif mode == "PA":
        img = img.quantize(colors=len(GREYS) + 2, method=Image.Quantize.FASTOCTREE)
    p = tmp_path / f"t_{mode}.png"
    img.save(p)
    labels = read_target(p, g.shape[1], g.shape[0], tones=tones)
    assert labels.dtype == np.int8 and labels.shape == g.shape
    # Quantisation may move a grey by a level or two; compare with what the file holds.
    held = np.asarray(Image.open(p).convert("RGBA"))
    want = _expected(held[..., :3].astype(float).mean(-1).round().astype(np.uint8), tones)
    if mode in ("LA", "RGBA", "PA"):
        want = np.where(held[..., 3] < 128, -1, want).astype(np.int8)
        assert labels[0, 0] == -1 and labels[1, 1] == -1 and labels[1, 2] >= 0
    np.testing.assert_array_equal(labels, want)


def test_exact_thresholds_rgb(tmp_path: Path):
    g = _grey_image()
    p = tmp_path / "g.png"
    Image.fromarray(np.stack([g] * 3, -1), "RGB").save(p)
    np.testing.assert_array_equal(read_target(p, len(GREYS), 3, tones=2)[0], _expected(GREYS, 2))
    np.testing.assert_array_equal(read_target(p, len(GREYS), 3, tones=3)[0], _expected(GREYS, 3))
    # 127/255 < 0.5 ≤ 128/255; 84/255 < 1/3 ≤ 85/255; 169/255 < 2/3 ≤ 170/255.
    assert list(_expected(np.array([127, 128], np.uint8), 2)) == [0, 1]
    assert list(_expected(np.array([84, 85, 169, 170], np.uint8), 3)) == [0, 1, 1, 2]


def test_grey_is_the_mean_of_rgb(tmp_path: Path):
    # (255, 0, 0) has mean 1/3: lit with 3 tones? 85/255 = 1/3 exactly -> lit; with 2 tones -> shadow.
    rgb = np.array([[[255, 0, 0], [255, 255, 0], [0, 0, 120], [255, 255, 255]]], dtype=np.uint8)
    p = tmp_path / "c.png"
    Image.fromarray(rgb, "RGB").save(p)
    assert list(read_target(p, 4, 1, tones=2)[0]) == [0, 1, 0, 1]
    assert list(read_target(p, 4, 1, tones=3)[0]) == [1, 2, 0, 2]


def test_16bit_grey(tmp_path: Path):
    levels = np.array([[0, 32767, 32768, 21845, 21846, 43690, 43691, 65535]], dtype=np.uint16)
    p = tmp_path / "g16.png"
    Image.fromarray(levels).save(p)
    assert Image.open(p).mode in ("I;16", "I")
    assert list(read_target(p, 8, 1, tones=2)[0]) == [0, 0, 1, 0, 0, 1, 1, 1]
    g = levels[0] / 65535.0
    assert list(read_target(p, 8, 1, tones=3)[0]) == [int(x >= 1 / 3) + int(x >= 2 / 3) for x in g]


def test_1bit(tmp_path: Path):
    a = np.array([[0, 1, 1, 0]], dtype=bool)
    p = tmp_path / "b.png"
    Image.fromarray(a).save(p)
    assert list(read_target(p, 4, 1)[0]) == [0, 1, 1, 0]


def test_palette_nearest_colour(tmp_path: Path):
    palette = {"shadow": [0.1, 0.1, 0.4], "lit": [0.9, 0.7, 0.5], "highlight": [1, 1, 1]}
    rgb = (np.array([[[0.12, 0.1, 0.45], [0.85, 0.7, 0.5], [0.98, 0.97, 0.99], [0.9, 0.75, 0.6], [0.3, 0.3, 0.5]]]) * 255).round().astype(np.uint8)
    p = tmp_path / "pal.png"
    Image.fromarray(rgb, "RGB").save(p)
    assert list(read_target(p, 5, 1, tones=3, palette=palette)[0]) == [0, 1, 2, 1, 0]
    # With 2 tones the highlight colour is not a choice.
    assert list(read_target(p, 5, 1, tones=2, palette=palette)[0]) == [0, 1, 1, 1, 0]
    with pytest.raises(ShadingRigError, match=r"pal.png: the palette has no 'highlight' colour"):
        read_target(p, 5, 1, tones=3, palette={"shadow": [0, 0, 0], "lit": [1, 1, 1]})


def test_wrong_size_message(tmp_path: Path):
    p = tmp_path / "paint" / "key.png"
    p.parent.mkdir()
    Image.new("RGB", (300, 200)).save(p)
    with pytest.raises(ShadingRigError) as e:
        read_target(p, 256, 256)
    assert str(e.value) == (
        f"{p} is 300×200 but the camera is 256×256 (or 2× to 8× that): render the template with `shadingrig paintover` "
        "or resize"
    )


def test_missing_unreadable_and_not_images(tmp_path: Path):
    with pytest.raises(ShadingRigError, match=r"nope.png: the target does not exist"):
        read_target(tmp_path / "nope.png", 4, 4)
    with pytest.raises(ShadingRigError, match=r"is a folder, not an image"):
        read_target(tmp_path, 4, 4)
    (tmp_path / "notes.png").write_text("this is not an image")
    with pytest.raises(ShadingRigError, match=r"notes.png: not an image"):
        read_target(tmp_path / "notes.png", 4, 4)
    good = tmp_path / "good.png"
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)).save(good)
    (tmp_path / "cut.png").write_bytes(good.read_bytes()[:200])
    with pytest.raises(ShadingRigError, match=r"cut.png: cannot read the image"):
        read_target(tmp_path / "cut.png", 64, 64)


@pytest.mark.parametrize("tones", [2, 3])
def test_write_labels_png_round_trip(tmp_path: Path, tones: int):
    rng = np.random.default_rng(tones)
    labels = rng.integers(-1, tones, size=(17, 23)).astype(np.int8)
    p = write_labels_png(tmp_path / "sub" / "labels.png", labels, tones)
    assert p.exists()
    img = Image.open(p)
    assert img.mode == "RGBA" and img.size == (23, 17)
    np.testing.assert_array_equal(read_target(p, 23, 17, tones=tones), labels)
    rgba = label_rgba(labels, tones)
    assert (rgba[labels < 0, 3] == 0).all() and (rgba[labels >= 0, 3] == 255).all()
    greys = np.round(np.asarray(TEMPLATE_GREYS[tones]) * 255)
    for t in range(tones):
        assert (rgba[labels == t, 0] == greys[t]).all()


def test_template_greys_read_as_their_tones():
    for tones, greys in TEMPLATE_GREYS.items():
        g = np.round(np.asarray(greys) * 255) / 255
        rgb = np.repeat(g[None, :, None], 3, axis=-1)
        assert list(labels_from_rgb(rgb, None, tones)[0]) == list(range(tones))


def test_check_target():
    labels = np.array([[-1, 0, 1], [1, -1, 0]], dtype=np.int8)
    mask = np.array([[True, True, False], [False, True, True]])
    care = check_target(labels, mask, "paint/a.png")
    np.testing.assert_array_equal(care, [[False, True, False], [False, False, True]])
    with pytest.raises(ShadingRigError, match=r"paint/a.png: no painted pixel falls on the mesh \(every pixel is transparent\)"):
        check_target(np.full((2, 3), -1, np.int8), mask, "paint/a.png")
    with pytest.raises(ShadingRigError, match=r"its 2 painted pixels all lie off the mesh"):
        check_target(np.array([[-1, -1, 1], [1, -1, -1]], np.int8), mask, "paint/a.png")
    with pytest.raises((ShadingRigError, TypeError)):  # TypeError under jaxtyping's shape checks
        check_target(labels, mask[:1], "paint/a.png")


# ------------------------------------------------------------------ hostile files (issue 10)
def test_a_target_of_the_wrong_size_is_refused_from_its_header(tmp_path, monkeypatch):
    """An 8000² target was decoded (2.2 GB, 9.6 s) before its size was refused; a bomb raised Pillow's error."""
    from PIL import ImageFile

    from shadingrig.fit import read_target

    big = tmp_path / "big.png"
    Image.new("L", (8000, 8000), 0).save(big)
    loads = []
    real_load = ImageFile.ImageFile.load
    monkeypatch.setattr(ImageFile.ImageFile, "load", lambda self: loads.append(1) or real_load(self))
    with pytest.raises(ShadingRigError, match=r"big.png is 8000×8000 but the camera is 64×64"):
        read_target(big, 64, 64)
    assert loads == []  # refused before the pixels were decoded
    monkeypatch.setattr(Image, "MAX_IMAGE_PIXELS", 1000)  # Pillow then takes a 64² image for a bomb
    small = tmp_path / "small.png"
    Image.new("L", (64, 64), 0).save(small)
    with pytest.raises(ShadingRigError, match="decompression bomb"):
        read_target(small, 64, 64)


def test_targets_that_are_folders_or_link_loops_say_so(tmp_path):
    from shadingrig.fit import read_target

    (tmp_path / "dir.png").mkdir()
    with pytest.raises(ShadingRigError, match="dir.png: the target is a folder, not an image"):
        read_target(tmp_path / "dir.png", 8, 8)
    loop = tmp_path / "loop.png"
    loop.symlink_to(tmp_path / "loop.png")
    with pytest.raises(ShadingRigError, match="loop.png: the target is a symbolic link that leads nowhere"):
        read_target(loop, 8, 8)
