"""Painted targets: PNG images read as tone labels, and label images written back.

A target is painted over the camera's view of the mesh, at the camera's size.
Each pixel becomes a label::

    −1  not cared for (alpha < 0.5, or off the mesh once checked)
     0  shadow
     1  lit
     2  highlight (3 tones only)

Without a palette the grey level ``g = (R + G + B) / 3`` in [0, 1] decides:
2 tones: shadow where ``g < 1/2``, lit otherwise; 3 tones: shadow where
``g < 1/3``, lit where ``g < 2/3``, highlight otherwise. With a palette
(tone name → ``(r, g, b)`` in [0, 1]) each pixel takes the tone of the
nearest colour (Euclidean in RGB; ties go to the darker tone).

The greys of :data:`TEMPLATE_GREYS` (what ``shadingrig paintover`` writes)
read back as their own tones.

A painting at an integer multiple ``k`` of the camera's size (``k W × k H``,
what a paint tool gives back from a template upscaled for painting) is
area-downsampled to the camera's size before it is classified: each output
pixel's alpha is the mean alpha of its ``k × k`` block, and its colour the
alpha-weighted mean colour there (colour under transparent pixels does not
count), for ``k`` up to :data:`MULTIPLE_MAX`. Any other size is refused.
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from jaxtyping import Bool, Float, Int, Int8, UInt8

from shadingrig.rigs import HIGHLIGHT, LIT, OFF, SHADOW, TONE_NAME, ShadingRigError, write_bytes_atomic
from shadingrig.rigs.internal import IMAGE_SIDE_MAX, why_not_a_file

NOT_CARED = OFF
"""Label of a pixel the painting does not constrain (the tone code of a pixel off the mesh)."""

Palette = Mapping[str, Sequence[float | int] | np.ndarray]
"""Tone name (``"shadow"``, ``"lit"``, ``"highlight"``) → painted colour ``(r, g, b)`` in [0, 1]."""

PAINTED_TONES: dict[int, tuple[int, ...]] = {2: (SHADOW, LIT), 3: (SHADOW, LIT, HIGHLIGHT)}
"""The tone codes a painting of 2 or 3 tones holds, in label order."""

TONE_NAMES: dict[int, tuple[str, ...]] = {n: tuple(TONE_NAME[c] for c in codes) for n, codes in PAINTED_TONES.items()}
"""Their names (a job's palette's keys): ``("shadow", "lit")`` and ``("shadow", "lit", "highlight")``."""

MULTIPLE_MAX = 8
"""The largest whole multiple of the camera's size a painting may have (it is area-downsampled); larger
ones are refused from the header, like any other size (an 8000² painting for a 64² camera is not a template
upscaled for painting)."""

TEMPLATE_GREYS: dict[int, tuple[float, ...]] = {2: (0.3, 0.85), 3: (0.15, 0.5, 0.9)}
"""Grey level (0–1) of each tone in templates and label PNGs; each reads back as its own tone."""


def _where(path: str | os.PathLike[str]) -> str:
    return str(path)


def size_multiple(image_size: tuple[int, int], size: tuple[int, int]) -> int | None:
    """The whole ``k`` in ``[1, MULTIPLE_MAX]`` with ``image_size == (k W, k H)`` for ``size == (W, H)``, else ``None``."""
    (w, h), (cw, ch) = (int(x) for x in image_size), (int(x) for x in size)
    if cw <= 0 or ch <= 0 or w % cw or h % ch or w // cw != h // ch or not 1 <= w // cw <= MULTIPLE_MAX:
        return None
    return w // cw


def area_downsample(
    rgb: Float[np.ndarray, "H W 3"], alpha: Float[np.ndarray, "H W"] | None, k: int
) -> tuple[Float[np.ndarray, "h w 3"], Float[np.ndarray, "h w"] | None]:
    """Box-filter an image by the whole factor ``k`` (``H`` and ``W`` multiples of ``k``).

    ``alpha' = mean(alpha)`` over each ``k × k`` block and ``rgb' = Σ alpha·rgb / Σ alpha`` there (the plain
    mean where a block is fully transparent), so the colour under transparent pixels does not bleed in.
    """
    if k == 1:
        return rgb, alpha
    h, w = rgb.shape[0] // k, rgb.shape[1] // k
    blocks = rgb.reshape(h, k, w, k, 3)
    if alpha is None:
        return blocks.mean(axis=(1, 3)), None
    a = alpha.reshape(h, k, w, k)
    total = a.sum(axis=(1, 3))
    weighted = (blocks * a[..., None]).sum(axis=(1, 3))
    mean = np.where(total[..., None] > 0, weighted / np.maximum(total, 1e-300)[..., None], blocks.mean(axis=(1, 3)))
    return mean, total / (k * k)


def _pixels(path: str | os.PathLike[str], size: tuple[int, int] | None = None, *, multiples: bool = False
            ) -> tuple[Float[np.ndarray, "H W 3"], Float[np.ndarray, "H W"] | None, tuple[int, int]]:
    """Open an image: RGB in [0, 1], alpha in [0, 1] or ``None``, and its ``(width, height)`` as stored.

    With ``size``, an image of another size is refused from its header, before its pixels are decoded
    (a decompression bomb or an 8000² painting costs nothing); images past ``IMAGE_SIDE_MAX`` a side always are.
    With ``multiples``, an image at a whole multiple of ``size`` is accepted and area-downsampled to ``size``
    (:func:`area_downsample`).
    """
    from PIL import Image, UnidentifiedImageError

    name = _where(path)
    p = Path(path)
    if not p.is_file():
        raise ShadingRigError(f"{name}: the target {why_not_a_file(p, 'an image')}: paint it over the template from `shadingrig paintover`")
    try:
        with Image.open(p) as img:
            w, h = img.size
            k = 1
            if size is not None and (w, h) != tuple(int(x) for x in size):
                k = size_multiple((w, h), size) if multiples else None
                if k is None:
                    also = f" (or 2× to {MULTIPLE_MAX}× that)" if multiples else ""
                    raise ShadingRigError(
                        f"{name} is {w}×{h} but the camera is {size[0]}×{size[1]}{also}: "
                        "render the template with `shadingrig paintover` or resize"
                    )
            if max(w, h) > IMAGE_SIDE_MAX:
                raise ShadingRigError(f"{name} is {w}×{h}: images are at most {IMAGE_SIDE_MAX} pixels a side")
            img.load()
            mode = img.mode
            size = img.size
            if mode in ("I;16", "I;16L", "I;16B", "I;16N", "I"):
                # A PNG holds at most 16 bits per channel: grey 0–65535.
                g = np.asarray(img, dtype=np.float64) / 65535.0
                rgb, alpha = np.repeat(np.clip(g, 0, 1)[..., None], 3, axis=-1), None
            elif mode == "F":
                g = np.clip(np.asarray(img, dtype=np.float64), 0, 1)
                rgb, alpha = np.repeat(g[..., None], 3, axis=-1), None
            else:
                # palette and grey PNGs keep their transparency in a tRNS chunk (img.info), not in a band
                has_alpha = mode in ("RGBA", "LA", "PA", "La", "RGBa") or "transparency" in img.info
                a = np.asarray(img.convert("RGBA" if has_alpha else "RGB"), dtype=np.float64) / 255.0
                rgb, alpha = a[..., :3], (a[..., 3] if has_alpha else None)
            rgb, alpha = area_downsample(rgb, alpha, k)
    except ShadingRigError:
        raise
    except UnidentifiedImageError:
        raise ShadingRigError(f"{name}: not an image that can be read (save the painting as PNG)") from None
    except Image.DecompressionBombError as e:
        raise ShadingRigError(f"{name}: refused as a decompression bomb ({e})") from None
    except (OSError, ValueError, SyntaxError) as e:
        raise ShadingRigError(f"{name}: cannot read the image ({e}); save it again as PNG") from None
    return rgb, alpha, size


def _check_palette(palette: Palette, tones: int, name: str) -> Float[np.ndarray, "T 3"]:
    needed = TONE_NAMES[tones]
    missing = [n for n in needed if n not in palette]
    if missing:
        raise ShadingRigError(
            f"{name}: the palette has no {' or '.join(repr(m) for m in missing)} colour: "
            f"with {tones} tones give {', '.join(needed)} as [r, g, b] in 0-1"
        )
    return np.asarray([palette[n] for n in needed], dtype=np.float64).reshape(len(needed), 3)


def labels_from_rgb(
    rgb: Float[np.ndarray, "H W 3"],
    alpha: Float[np.ndarray, "H W"] | None,
    tones: int = 2,
    palette: Palette | None = None,
    name: str = "target",
) -> Int8[np.ndarray, "H W"]:
    """Tone labels of an RGB image in [0, 1] (see the module doc for the rule).

    **Arguments:** ``rgb (H, W, 3)`` and ``alpha (H, W)`` (or ``None``) in
    [0, 1]; ``tones`` 2 or 3; ``palette`` tone name → colour, or ``None`` for
    grey levels; ``name`` for messages.

    **Returns:** int8 labels ``(H, W)``: −1 where ``alpha < 0.5``, else 0, 1 (or 2).
    """
    if tones not in TONE_NAMES:
        raise ShadingRigError(f"{name}: tones must be 2 or 3, got {tones!r}")
    if palette is None:
        g = rgb.mean(axis=-1)
        if tones == 2:
            labels = (g >= 0.5).astype(np.int8)
        else:
            labels = ((g >= 1.0 / 3.0).astype(np.int8) + (g >= 2.0 / 3.0).astype(np.int8)).astype(np.int8)
    else:
        colours = _check_palette(palette, tones, name)
        d2 = ((rgb[..., None, :] - colours) ** 2).sum(axis=-1)  # (H, W, T)
        labels = np.argmin(d2, axis=-1).astype(np.int8)
    if alpha is not None:
        labels[alpha < 0.5] = NOT_CARED
    return labels


def read_target(
    path: str | os.PathLike[str],
    width: int,
    height: int,
    tones: int = 2,
    palette: Palette | None = None,
    note: Callable[[str], None] | None = None,
) -> Int8[np.ndarray, "H W"]:
    """Read a painted target as tone labels (−1 not cared, 0 shadow, 1 lit, 2 highlight).

    Any image Pillow reads, PNG first: 8 or 16 bit, grey, grey + alpha, RGB,
    RGBA, palette-mode (with ``tRNS`` transparency). Grey levels or the
    palette decide the tone (module doc); pixels with alpha < 0.5 are not
    cared for.

    **Arguments:** ``path``; ``width``, ``height`` the camera's size in
    pixels, which the image must have, or a whole multiple of (area-downsampled,
    module doc); ``tones`` 2 or 3; ``palette`` tone name → ``(r, g, b)`` in
    [0, 1], or ``None``; ``note`` called with one line when the image was downsampled.

    **Returns:** int8 labels ``(height, width)``, row 0 the top of the image.

    Raises ``ShadingRigError`` naming the file when it is missing, not an
    image, unreadable, of another size, or when the palette lacks a colour.
    """
    name = _where(path)
    rgb, alpha, (w, h) = _pixels(path, (int(width), int(height)), multiples=True)
    if note is not None and (w, h) != (int(width), int(height)):
        note(f"{name} is {w}×{h}, {w // int(width)}× the camera's {width}×{height}: area-downsampled to "
             f"{width}×{height} before reading its tones")
    return labels_from_rgb(rgb, alpha, tones, palette, name)


def check_target(
    labels: Int[np.ndarray, "H W"], mask: Bool[np.ndarray, "H W"], path: str | os.PathLike[str]
) -> Bool[np.ndarray, "H W"]:
    """The cared-for mesh pixels of a target, refusing a target that paints none.

    ``care = (labels ≥ 0) ∧ mask``; painted pixels off the mesh are ignored.

    **Arguments:** ``labels`` from :func:`read_target`; ``mask`` the
    G-buffer's mesh mask for the same camera; ``path`` for the message.

    **Returns:** the boolean ``care`` image ``(H, W)``.

    Raises ``ShadingRigError`` when no cared-for pixel falls on the mesh.
    """
    labels = np.asarray(labels)
    mask = np.asarray(mask, dtype=bool)
    if labels.shape != mask.shape:
        raise ShadingRigError(f"{_where(path)}: the target is {labels.shape[1]}×{labels.shape[0]} but the mesh mask is {mask.shape[1]}×{mask.shape[0]}")
    care = (labels >= 0) & mask
    if not care.any():
        painted = int((labels >= 0).sum())
        why = "every pixel is transparent" if painted == 0 else f"its {painted} painted pixels all lie off the mesh"
        raise ShadingRigError(
            f"{_where(path)}: no painted pixel falls on the mesh ({why}): paint over the template "
            "from `shadingrig paintover`, which shows where the mesh is, with opaque pixels"
        )
    return care


def label_rgba(labels: Int[np.ndarray, "H W"], tones: int = 2) -> UInt8[np.ndarray, "H W 4"]:
    """8-bit RGBA of a label image in :data:`TEMPLATE_GREYS` (alpha 0 where the label is −1).

    Labels ≥ ``tones`` (e.g. outline) are clipped to the last tone.
    """
    if tones not in TEMPLATE_GREYS:
        raise ShadingRigError(f"tones must be 2 or 3, got {tones!r}")
    labels = np.asarray(labels)
    greys = np.round(np.asarray(TEMPLATE_GREYS[tones]) * 255.0).astype(np.uint8)
    g = greys[np.clip(labels, 0, tones - 1)]
    out = np.empty(labels.shape + (4,), dtype=np.uint8)
    out[..., :3] = g[..., None]
    out[..., 3] = np.where(labels >= 0, 255, 0)
    out[labels < 0, :3] = 0
    return out


def png_bytes(rgba: UInt8[np.ndarray, "H W C"]) -> bytes:
    """An 8-bit RGB or RGBA array encoded as PNG."""
    from PIL import Image

    a = np.ascontiguousarray(rgba, dtype=np.uint8)
    buf = io.BytesIO()
    Image.fromarray(a, "RGBA" if a.shape[-1] == 4 else "RGB").save(buf, format="PNG")
    return buf.getvalue()


def write_labels_png(path: str | os.PathLike[str], labels: Int[np.ndarray, "H W"], tones: int = 2) -> Path:
    """Write a label image as an 8-bit RGBA PNG (atomic) that :func:`read_target` reads back as ``labels``."""
    return write_bytes_atomic(path, png_bytes(label_rgba(labels, tones)))
