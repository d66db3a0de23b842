"""RPL's released depth preprocessing, from outside: `rpl-depth-preprocess --offline` (the node's
own preprocessing on arrays, with config/depth/rpl_front_back.yaml) against OpenCV, the library
the released sim-to-sim image server calls: `(clip(cv2.resize(d, (w, h), INTER_CUBIC), 0.1, 2.0)
- 0.1) / 1.9 - 0.5`.

The opencv-python wheels (x86-64; 4.10 to 4.13 checked) hand a float32 cubic resize to Intel
IPP, whose weights are rounded differently from OpenCV's own code (a few to a few hundred ulp).
With IPP off OpenCV runs its own code, which the Rust side reproduces operation for operation:
bit for bit on x86-64, where the wheels' SIMD adds in the order reproduced. At the released 5x
(240 x 135 -> 48 x 27) both sample one pixel and agree exactly.
"""

import contextlib
import platform
import subprocess

import cv2
import numpy as np
import pytest

from conftest import REPO, bin_dir

CONFIG = REPO / "config/depth/rpl_front_back.yaml"
NEAR, FAR = 0.1, 2.0
X86 = platform.machine() in ("x86_64", "AMD64")


@contextlib.contextmanager
def opencv_own_code():
    """cv2 with IPP off (OpenCV's own resize), restored on leaving."""
    was = cv2.ipp.useIPP()
    cv2.ipp.setUseIPP(False)
    try:
        yield
    finally:
        cv2.ipp.setUseIPP(was)


def cv_resize(img, w, h):
    return cv2.resize(img, (w, h), interpolation=cv2.INTER_CUBIC)


def normalized(d):
    """The released clip and normalization, in float32 (NumPy keeps the Python floats weak)."""
    return (np.clip(d, NEAR, FAR) - NEAR) / (FAR - NEAR) - 0.5


def released(img, w, h):
    """The released image server's post-processing of one metric depth image."""
    return normalized(cv_resize(img, w, h))


def offline(tmp_path, images, out_w, out_h, *extra):
    """The node's preprocessing of `images` (float32 [n, h, w]) at out_w x out_h: (depth, resized)."""
    exe = bin_dir() / "rpl-depth-preprocess"
    if not exe.exists():
        pytest.fail(f"{exe} does not exist: build the workspace first (tests/run does)")
    n, h, w = images.shape
    src, dst = tmp_path / f"in_{w}x{h}.npz", tmp_path / f"out_{w}x{h}_{out_w}x{out_h}.npz"
    np.savez(src, depth=images)
    sets = [f"depth.preprocess.{k}={v}" for k, v in
            [("in_width", w), ("in_height", h), ("out_width", out_w), ("out_height", out_h)]]
    r = subprocess.run([str(exe), "--config", str(CONFIG), *[a for s in [*sets, *extra] for a in ("--set", s)],
                        "--offline", str(src), str(dst)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{n} images" in r.stdout, r.stdout
    with np.load(dst) as z:
        depth, resized = z["depth"], z["resized"]
    assert depth.dtype == resized.dtype == np.float32
    assert depth.shape == resized.shape == (n, out_h, out_w)
    return depth, resized


def depth_images(rng, n, h, w):
    """Random depth in [0.05, 3] m (below near, inside, beyond far) with step edges: constant
    rectangles (boxes, stair treads) at the extremes and in between, and one row-banded stair."""
    imgs = rng.uniform(0.05, 3.0, (n, h, w)).astype(np.float32)
    for img in imgs[:-1]:
        for _ in range(6):
            y0, x0 = rng.integers(0, h), rng.integers(0, w)
            y1, x1 = y0 + rng.integers(1, h // 2 + 2), x0 + rng.integers(1, w // 2 + 2)
            img[y0:y1, x0:x1] = rng.choice([0.05, 3.0, rng.uniform(0.05, 3.0)])
    bands = max(h // 7, 1)
    imgs[-1] = (0.3 + 0.25 * (np.arange(h) // bands))[:, None].astype(np.float32)
    return imgs


SIZES = [  # (in_w, in_h, out_w, out_h): the released 5x, then non-integer ratios and an upsampling
    (240, 135, 48, 27),
    (240, 135, 50, 29),
    (240, 135, 37, 23),
    (240, 135, 7, 5),
    (100, 60, 33, 21),
    (64, 48, 48, 27),
    (31, 17, 45, 30),
]


# cv2's default resize of float32 cubic goes to IPP, whose weights are rounded differently from
# OpenCV's own code: measured over 30 seeds of these images, the two differ by up to 1.6e-5 after
# normalization and 1.0e-5 of the largest depth before it (none at 5x). The Rust side is held to
# OpenCV's own code exactly and to the IPP default within twice that.
IPP_NORMALIZED = 3e-5
IPP_RELATIVE = 2e-5


def is_5x(w, h, ow, oh):
    return (w, h) == (5 * ow, 5 * oh)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: "{}x{}->{}x{}".format(*s))
def test_the_offline_path_is_the_released_preprocessing(tmp_path, size):
    w, h, ow, oh = size
    rng = np.random.default_rng(w * 1000 + ow)
    imgs = depth_images(rng, 5, h, w)
    depth, _ = offline(tmp_path, imgs, ow, oh)
    assert (depth >= -0.5).all() and (depth <= 0.5).all()
    with opencv_own_code():
        own = np.stack([released(i, ow, oh) for i in imgs])
    own_diff = float(np.abs(depth - own).max())
    default = np.stack([released(i, ow, oh) for i in imgs])
    ipp_diff = float(np.abs(depth - default).max())
    print(f"{w}x{h}->{ow}x{oh}: max |rust - released| = {own_diff:.3g} (OpenCV's code), "
          f"{ipp_diff:.3g} (cv2 default, IPP)")
    assert own_diff <= 1e-5, own_diff
    if X86:
        assert np.array_equal(depth, own), own_diff
    if is_5x(w, h, ow, oh):
        # 5x samples pixel (5 r + 2, 5 c + 2): exact, whichever backend cv2 uses.
        assert np.array_equal(depth, default)
        assert np.array_equal(depth, normalized(imgs[:, 2::5, 2::5]))
    else:
        assert ipp_diff <= IPP_NORMALIZED, ipp_diff


@pytest.mark.parametrize("size", SIZES, ids=lambda s: "{}x{}->{}x{}".format(*s))
def test_the_resize_alone_is_opencvs_inter_cubic(tmp_path, size):
    """The unclipped resize (metres) against cv2.resize on the same images."""
    w, h, ow, oh = size
    rng = np.random.default_rng(7 + w + ow)
    imgs = depth_images(rng, 4, h, w)
    _, resized = offline(tmp_path, imgs, ow, oh)
    with opencv_own_code():
        own = np.stack([cv_resize(i, ow, oh) for i in imgs])
    default = np.stack([cv_resize(i, ow, oh) for i in imgs])
    own_diff = float(np.abs(resized - own).max())
    ipp_diff = float(np.abs(resized - default).max())
    print(f"{w}x{h}->{ow}x{oh}: max |rust resize - cv2.resize| = {own_diff:.3g} m (OpenCV's code), "
          f"{ipp_diff:.3g} m (default, IPP)")
    assert own_diff <= 1e-6 * float(np.abs(imgs).max()), own_diff
    if X86:
        assert np.array_equal(resized, own), own_diff
    if is_5x(w, h, ow, oh):
        assert np.array_equal(resized, default) and np.array_equal(resized, imgs[:, 2::5, 2::5])
    else:
        assert ipp_diff <= IPP_RELATIVE * float(np.abs(imgs).max()), ipp_diff
        # The cubic overshoots at the edges (beyond the input's range): no clip in this stage.
        assert resized.max() > imgs.max() or resized.min() < imgs.min()


def test_invalid_pixels_are_filled_before_the_resize(tmp_path):
    """+inf (a miss) reads 100 m, -inf near, NaN (nan: far) 100 m, before cv2's resize, which
    would otherwise spread NaN (0 * inf) into every output it touches."""
    rng = np.random.default_rng(3)
    for (w, h, ow, oh) in [(240, 135, 48, 27), (240, 135, 50, 29)]:
        imgs = depth_images(rng, 3, h, w)
        for img, bad in zip(imgs, [np.inf, -np.inf, np.nan]):
            mask = rng.random((h, w)) < 0.05
            img[mask] = bad
        img = imgs[0]
        img[:, : w // 4] = np.inf  # a whole region of misses
        depth, _ = offline(tmp_path, imgs, ow, oh)
        assert np.isfinite(depth).all()
        filled = np.where(np.isnan(imgs) | (imgs == np.inf), np.float32(100.0), imgs)
        filled = np.where(filled == -np.inf, np.float32(NEAR), filled).astype(np.float32)
        with opencv_own_code():
            want = np.stack([released(i, ow, oh) for i in filled])
        assert np.abs(depth - want).max() <= 1e-6
        assert (depth[0, :, : ow // 4 - 1] == 0.5).all(), "misses read far"
        # `nan: near` makes no measurement read near instead.
        depth, _ = offline(tmp_path, imgs, ow, oh, "depth.preprocess.nan=near")
        filled = np.where(np.isnan(imgs), np.float32(NEAR), filled).astype(np.float32)
        with opencv_own_code():
            want = np.stack([released(i, ow, oh) for i in filled])
        assert np.abs(depth - want).max() <= 1e-6


def test_an_array_of_the_wrong_shape_or_type_is_refused(tmp_path):
    exe = str(bin_dir() / "rpl-depth-preprocess")
    for name, arr, want in [("shape", np.zeros((2, 100, 240), np.float32), "want float32 [n, 135, 240]"),
                            ("dtype", np.zeros((2, 135, 240), np.float64), "is not float32"),
                            ("name", None, "no array `depth`")]:
        src = tmp_path / f"{name}.npz"
        if arr is None:
            np.savez(src, images=np.zeros((1, 135, 240), np.float32))
        else:
            np.savez(src, depth=arr)
        r = subprocess.run([exe, "--config", str(CONFIG), "--offline", str(src), str(tmp_path / "out.npz")],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode != 0 and want in r.stderr, (name, r.stderr)
