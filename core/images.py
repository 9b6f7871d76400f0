# SPDX-License-Identifier: GPL-3.0-or-later
"""Image output for the bake, through OpenImageIO only (no Blender).

Arrays here are (H, W[, C]) with row 0 at the bottom, as the renderer returns
them; files are written top row first, so every function flips once.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .comparison import DIFF_SCALE, FAIL_PERCENT, FAIL_THRESHOLD


class _OpenImageIO:
    """OpenImageIO, imported on first use: the add-on registers (and previews) without it.

    Blender ships it on its own path; the bpy wheel carries it in Blender's
    site-packages, which only the development tools put on sys.path.
    """

    def __getattr__(self, name: str):
        try:
            import OpenImageIO
        except ImportError as error:
            raise ImportError(
                "OpenImageIO is needed to write the bake's images and is not importable here "
                f"({error}); Blender ships it, a bare bpy wheel needs `pip install OpenImageIO` or Blender's "
                "own site-packages on sys.path"
            ) from error
        return getattr(OpenImageIO, name)


oiio = _OpenImageIO()


def require_openimageio() -> None:
    """Raise the ImportError that writing an image would raise, before any work is done."""
    oiio.ImageBuf  # noqa: B018  (the attribute access is the import)


MISMATCH_RGB = (1.0, 0.0, 1.0)  # coverage differs: magenta, outside any colour map
# A perceptual ramp (inferno's key colours): dark is small error, bright is large.
_RAMP = np.array(
    [
        [0.001, 0.000, 0.014],
        [0.258, 0.039, 0.406],
        [0.578, 0.148, 0.404],
        [0.865, 0.317, 0.226],
        [0.988, 0.645, 0.040],
        [0.988, 0.998, 0.645],
    ]
)


def _buf(pixels: np.ndarray) -> oiio.ImageBuf:
    a = np.ascontiguousarray(np.flipud(np.asarray(pixels, dtype=np.float32)))
    if a.ndim == 2:
        a = a[..., None]
    buf = oiio.ImageBuf(oiio.ImageSpec(a.shape[1], a.shape[0], a.shape[2], oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), a)
    return buf


def _write(buf: oiio.ImageBuf, path: Path, fmt) -> Path:
    path = Path(path)
    if not buf.write(str(path), fmt):
        raise OSError(f"could not write {path}: {buf.geterror()}")
    return path


def write_exr(path: Path, pixels: np.ndarray) -> Path:
    """A float EXR (depth, error and count buffers keep their values; nan stays nan)."""
    return _write(_buf(pixels), path, oiio.FLOAT)


def write_png(path: Path, rgb: np.ndarray) -> Path:
    """An 8-bit PNG preview of linear [0, 1] colour, encoded to sRGB."""
    c = np.clip(np.nan_to_num(np.asarray(rgb, dtype=np.float64)), 0.0, 1.0)
    c = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    return _write(_buf(c), path, oiio.UINT8)


def write_png_encoded(path: Path, rgb: np.ndarray) -> Path:
    """An 8-bit PNG of values already display-encoded (sheets read back from disk)."""
    return _write(_buf(np.clip(np.asarray(rgb)[..., :3], 0.0, 1.0)), path, oiio.UINT8)


def read_image(path: Path) -> np.ndarray:
    """(H, W, C) float32, row 0 at the bottom."""
    buf = oiio.ImageBuf(str(path))
    pixels = buf.get_pixels(oiio.FLOAT)
    if pixels is None or buf.has_error:
        raise OSError(f"could not read {path}: {buf.geterror()}")
    return np.flipud(np.asarray(pixels))


def colormap(
    values: np.ndarray, vmax: float, mask: np.ndarray | None = None, mismatch: np.ndarray | None = None
) -> np.ndarray:
    """(H, W, 3) ramp of values in [0, vmax]; black off `mask`, magenta on `mismatch`."""
    v = np.clip(np.nan_to_num(np.asarray(values, dtype=np.float64)) / max(vmax, 1e-30), 0.0, 1.0)
    x = v * (len(_RAMP) - 1)
    i = np.minimum(np.floor(x).astype(int), len(_RAMP) - 2)
    f = (x - i)[..., None]
    rgb = _RAMP[i] * (1 - f) + _RAMP[i + 1] * f
    if mask is not None:
        rgb[~np.asarray(mask, dtype=bool)] = 0.0
    if mismatch is not None:
        rgb[np.asarray(mismatch, dtype=bool)] = MISMATCH_RGB
    return rgb.astype(np.float32)


def image_test(a_rgb: np.ndarray, b_rgb: np.ndarray, diff_path: Path | None = None) -> dict:
    """Blender's render-test judgement: OpenImageIO compare, per-pixel threshold and allowed failing share.

    Colours are compared as the PNG previews store them (sRGB-encoded), as Blender's tests compare
    their PNG outputs; the magnified difference image is written to `diff_path`.
    """

    def encoded(rgb):
        c = np.clip(np.nan_to_num(np.asarray(rgb, dtype=np.float64)), 0.0, 1.0)
        return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)

    a, b = _buf(encoded(a_rgb)), _buf(encoded(b_rgb))
    comp = oiio.ImageBufAlgo.compare(a, b, FAIL_THRESHOLD, FAIL_THRESHOLD)
    total = a.spec().width * a.spec().height
    fail_percent = 100.0 * comp.nfail / max(total, 1)
    if diff_path is not None:
        diff = oiio.ImageBufAlgo.absdiff(a, b)
        diff = oiio.ImageBufAlgo.mul(diff, DIFF_SCALE)
        _write(diff, diff_path, oiio.UINT8)
    return {
        "passed": bool(fail_percent <= FAIL_PERCENT),
        "fail_percent": fail_percent,
        "failed_pixels": int(comp.nfail),
        "max_error": float(comp.maxerror),
        "mean_error": float(comp.meanerror),
        "fail_threshold": FAIL_THRESHOLD,
        "allowed_percent": FAIL_PERCENT,
    }


# ---- Sheets -----------------------------------------------------------------------------------

LABEL_HEIGHT = 22
BAR_HEIGHT = 26


def resize(rgb: np.ndarray, width: int) -> np.ndarray:
    """Scaled down to `width` (aspect kept); unchanged when already narrower."""
    h, w = rgb.shape[:2]
    if w <= width:
        return rgb
    height = max(int(round(h * width / w)), 1)
    buf = oiio.ImageBufAlgo.resize(
        _buf(rgb), roi=oiio.ROI(0, width, 0, height, 0, 1, 0, rgb.shape[2] if rgb.ndim == 3 else 1)
    )
    return np.flipud(np.asarray(buf.get_pixels(oiio.FLOAT)))


def _text(buf: oiio.ImageBuf, x: int, y: int, text: str, size: int = 14) -> bool:
    """Draw text with OpenImageIO's bundled fonts; False where no font is available."""
    try:
        return bool(oiio.ImageBufAlgo.render_text(buf, x, y, text, size, "", (1.0, 1.0, 1.0)))
    except Exception:  # an OIIO build without FreeType raises instead of returning False
        return False


def sheet(
    path: Path,
    panels: list[tuple[str, np.ndarray]],
    *,
    bars: dict[int, tuple[float, str]] | None = None,
    panel_width: int = 320,
) -> dict:
    """Panels side by side, each with a label above; `bars[i] = (vmax, unit)` adds a colour bar under panel i.

    Returns {"labels": True/False}: False when no font could be used (the panels are still written).
    """
    scaled = [(label, resize(np.nan_to_num(rgb[..., :3]), panel_width)) for label, rgb in panels]
    ph = max(p.shape[0] for _, p in scaled)
    pw = max(p.shape[1] for _, p in scaled)
    gap = 4
    width = len(scaled) * pw + (len(scaled) - 1) * gap
    height = LABEL_HEIGHT + ph + BAR_HEIGHT
    canvas = np.full((height, width, 3), 0.12, dtype=np.float32)  # top row first here
    for k, (_, p) in enumerate(scaled):
        x0 = k * (pw + gap)
        canvas[LABEL_HEIGHT : LABEL_HEIGHT + p.shape[0], x0 : x0 + p.shape[1]] = np.flipud(p)
    for k, (vmax, _unit) in (bars or {}).items():
        x0 = k * (pw + gap) + 8
        ramp = colormap(np.linspace(0, vmax, max(pw - 90, 8))[None, :].repeat(8, axis=0), vmax)
        y0 = LABEL_HEIGHT + ph + 6
        canvas[y0 : y0 + 8, x0 : x0 + ramp.shape[1]] = ramp
    buf = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    buf.set_pixels(oiio.ROI(), np.ascontiguousarray(canvas))
    labels = True
    for k, (label, _) in enumerate(scaled):
        labels &= _text(buf, k * (pw + gap) + 6, 16, label)
    for k, (vmax, unit) in (bars or {}).items():
        x0 = k * (pw + gap) + 8
        labels &= _text(buf, x0, LABEL_HEIGHT + ph + 24, "0", 11)
        labels &= _text(buf, x0 + max(pw - 150, 20), LABEL_HEIGHT + ph + 24, f"{vmax:g} {unit}", 11)
    c = np.clip(np.asarray(buf.get_pixels(oiio.FLOAT)), 0, 1)
    c = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    out = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    out.set_pixels(oiio.ROI(), np.ascontiguousarray(c.astype(np.float32)))
    _write(out, path, oiio.UINT8)
    return {"labels": bool(labels)}
