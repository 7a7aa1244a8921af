"""OpenVLA's LIBERO image preprocessing, in numpy, matching TensorFlow's ops.

OpenVLA's client (openvla/openvla ``experiments/robot/libero/libero_utils.py`` and
``experiments/robot/openvla_utils.py``) prepares each frame with TensorFlow before it goes to
the model; its ``/act`` server does none of it. The steps, in order:

1. render 256x256 and rotate 180 degrees (``LiberoEnv`` observations are already upright);
2. ``tf.image.encode_jpeg`` then ``decode_image``: the RLDS data set stored JPEGs, so the
   model was trained on their artefacts (quality 95, 4:2:0 chroma; TensorFlow decodes with
   libjpeg's fast integer IDCT);
3. ``tf.image.resize(..., method="lanczos3", antialias=True)`` to 224: TensorFlow's
   ``ScaleAndTranslate`` kernel, reproduced here in float32 in its order of operations (PIL's
   LANCZOS is another filter: a grey level or two off);
4. round, clip to [0, 255], uint8;
5. for the ``image_aug`` checkpoints (every released LIBERO one), the centre crop of area 0.9
   (side sqrt(0.9)) resized back to 224 by ``tf.image.crop_and_resize`` (bilinear), through
   ``convert_image_dtype`` both ways.

``tests/test_openvla_preprocess.py`` holds this against TensorFlow's own output on real LIBERO
frames (``fixtures/openvla_preprocess/``).
"""

from __future__ import annotations

import io
from functools import lru_cache

import numpy as np

JPEG_QUALITY = 95  # tf.image.encode_jpeg's default
RESIZE = 224
CROP_AREA = 0.9


def openvla_image(upright: np.ndarray, *, center_crop: bool = True, size: int = RESIZE,
                  decoder: str = "auto") -> np.ndarray:
    """The 224x224 uint8 image OpenVLA's LIBERO client sends, from an upright 256x256 frame."""
    img = check_image(upright)
    img = lanczos3_resize(jpeg_roundtrip(img, decoder=decoder), size)
    return crop_and_resize_center(img, CROP_AREA) if center_crop else img


def check_image(image) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
        raise ValueError(f"expected an HxWx3 uint8 image, got shape {img.shape} dtype {img.dtype}")
    return np.ascontiguousarray(img)


DECODERS = ("auto", "simplejpeg", "pil")


def jpeg_roundtrip(img: np.ndarray, quality: int = JPEG_QUALITY, *, decoder: str = "auto") -> np.ndarray:
    """Encode and decode as TensorFlow does. PIL's encoder (libjpeg-turbo, accurate DCT, quality
    95, 4:2:0) writes TensorFlow's bytes; TensorFlow decodes with the fast integer IDCT and fancy
    upsampling, which PIL cannot be asked for, so decoding goes through simplejpeg (the same
    libjpeg-turbo with ``fastdct``). ``decoder="pil"`` (the fallback without simplejpeg) uses the
    accurate IDCT: a few grey levels off (the golden test prints by how much)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=quality, subsampling="4:2:0")
    data = buf.getvalue()
    if decoder == "auto":
        decoder = "simplejpeg" if _has_simplejpeg() else "pil"
    if decoder == "simplejpeg":
        import simplejpeg

        return simplejpeg.decode_jpeg(data, colorspace="RGB", fastdct=True, fastupsample=False)
    if decoder == "pil":
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    raise ValueError(f"unknown JPEG decoder {decoder!r}; expected 'auto', 'simplejpeg' or 'pil'")


@lru_cache(maxsize=1)
def _has_simplejpeg() -> bool:
    try:
        import simplejpeg  # noqa: F401
    except ImportError:
        return False
    return True


def _lanczos3(x: np.ndarray) -> np.ndarray:
    """TensorFlow's ``LanczosKernelFunc`` with radius 3, in float32."""
    pi, radius = np.float32(3.14159265359), np.float32(3.0)
    x = np.abs(x.astype(np.float32))
    with np.errstate(divide="ignore", invalid="ignore"):
        w = radius * np.sin(pi * x) * np.sin(pi * x / radius) / (pi * pi * x * x)
    w = np.where(x <= np.float32(1e-3), np.float32(1.0), w)
    return np.where(x > radius, np.float32(0.0), w).astype(np.float32)


@lru_cache(maxsize=16)
def _spans(output_size: int, input_size: int) -> tuple[np.ndarray, np.ndarray]:
    """``ComputeSpansCore`` for lanczos3 with antialias, translation 0: (starts, weights)."""
    f32 = np.float32
    scale = f32(output_size) / f32(input_size)
    inv_scale = f32(1.0 / scale)
    kernel_scale = max(inv_scale, f32(1.0))
    radius = f32(3.0) * kernel_scale
    span_size = min(2 * int(np.ceil(radius)) + 1, input_size)
    starts = np.zeros(output_size, dtype=np.int64)
    weights = np.zeros((output_size, span_size), dtype=np.float32)
    for x in range(output_size):
        sample = (f32(x) + f32(0.5)) * inv_scale
        if sample < 0 or sample > input_size:
            continue
        start = int(np.clip(np.ceil(sample - radius - f32(0.5)), 0, input_size - 1))
        end = int(np.clip(np.floor(sample + radius - f32(0.5)), 0, input_size - 1)) + 1
        pos = (np.arange(start, end, dtype=np.float32) + f32(0.5) - sample) * (f32(1.0) / kernel_scale)
        w = _lanczos3(pos)
        total = f32(0.0)
        for v in w:  # summed in order, in float32, as the kernel does
            total = f32(total + v)
        if abs(total) >= 1000.0 * np.finfo(np.float32).tiny:
            weights[x, : end - start] = w * (f32(1.0) / total)
        starts[x] = start
    return starts, weights


def lanczos3_resize(img: np.ndarray, size: int) -> np.ndarray:
    """``tf.image.resize(img, (size, size), "lanczos3", antialias=True)``, then round, clip, uint8."""
    h, w, _ = img.shape
    src = img.astype(np.float32)
    rows = _gather(src, *_spans(size, h), axis=0)  # rows first, as GatherSpans does
    out = _gather(rows, *_spans(size, w), axis=1)
    return np.clip(np.round(out), 0, 255).astype(np.uint8)


def _gather(src: np.ndarray, starts: np.ndarray, weights: np.ndarray, axis: int) -> np.ndarray:
    n_in = src.shape[axis]
    moved = np.moveaxis(src, axis, 0)
    acc = np.zeros((len(starts),) + moved.shape[1:], dtype=np.float32)
    for j in range(weights.shape[1]):  # accumulate span positions in order: float32 sums are not associative
        idx = np.minimum(starts + j, n_in - 1)
        wj = np.where(starts + j < n_in, weights[:, j], np.float32(0.0)).astype(np.float32)
        acc += wj.reshape((-1,) + (1,) * (moved.ndim - 1)) * moved[idx]
    return np.moveaxis(acc, 0, axis)


def crop_and_resize_center(img: np.ndarray, area: float = CROP_AREA) -> np.ndarray:
    """OpenVLA's centre crop: ``convert_image_dtype`` to float, ``tf.image.crop_and_resize`` of the
    box with side sqrt(area) to the same size (bilinear), clip, ``convert_image_dtype`` back."""
    f32 = np.float32
    h, w, _ = img.shape
    side = np.clip(np.sqrt(f32(area)), f32(0), f32(1)).astype(np.float32)
    lo = ((f32(1) - side) / f32(2)).astype(np.float32)
    hi = (lo + side).astype(np.float32)
    image = img.astype(np.float32) * f32(1.0 / 255)
    ys, ty, by, ly = _bilinear_axis(lo, hi, h, h)
    xs, lx, rx, lxw = _bilinear_axis(lo, hi, w, w)
    tl, tr = image[ty][:, lx], image[ty][:, rx]
    bl, br = image[by][:, lx], image[by][:, rx]
    xl = lxw.reshape(1, -1, 1)
    top = tl + (tr - tl) * xl
    bottom = bl + (br - bl) * xl
    crop = top + (bottom - top) * ly.reshape(-1, 1, 1)
    crop = np.clip(crop, f32(0), f32(1))
    return np.clip(np.trunc(crop * f32(255.5)), 0, 255).astype(np.uint8)  # saturate_cast truncates


def _bilinear_axis(lo, hi, in_size: int, out_size: int):
    """crop_and_resize's sample positions on one axis: (positions, low index, high index, lerp)."""
    f32 = np.float32
    step = (hi - lo) * f32(in_size - 1) / f32(out_size - 1)
    pos = (lo * f32(in_size - 1) + np.arange(out_size, dtype=np.float32) * f32(step)).astype(np.float32)
    low = np.floor(pos).astype(np.int64)
    high = np.ceil(pos).astype(np.int64)
    return pos, low, high, (pos - low).astype(np.float32)
