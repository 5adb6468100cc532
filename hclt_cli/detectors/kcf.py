"""The Fast Detector (FD): a Kernelized Correlation Filter on grayscale pixels.

Henriques, Caseiro, Martins, Batista, "High-Speed Tracking with Kernelized Correlation
Filters", IEEE TPAMI 37(3), 2015 — "TPAMI" below. The paper's HCLT uses KCF with
grayscale features as its FD; this is our own implementation of it with
``cv2.dft``/``cv2.mulSpectrums``, shaped for the closed loop:

- ``detect`` searches around whatever centre the loop passes (the observer's prediction,
  a recovery candidate), not around the filter's own last position;
- ``Detection.score`` is the raw response peak, the paper's ``c_det`` for the FD, and
  ``extras["psr"]`` the peak-to-sidelobe ratio, a second confidence cue;
- ``update(frame, box, rate)`` re-trains from any box, the loop's "RD-dependent template
  update"; ``rate=1.0`` discards the old model.

Fixed size. Like the paper's FD, this filter does no scale estimation: ``detect`` returns
a box of the size last trained (``init`` or ``update``) and ignores its ``size``
argument, which the :class:`~hclt_cli.detectors.base.Detector` protocol passes so that
the RDs can size their search region. Only ``update`` with a box of another size changes
the size.

Fixed internal resolution. The padded search patch (``padding`` × the box) is resampled
to a template whose larger side is ``template_size`` pixels, whatever the box size. The
cost per call is therefore nearly independent of the target's size, and a model trained
at one box size can be interpolated with a patch taken at another: both live on the same
grid, in which the target always covers ``1/padding`` of each side.

Pixel convention: the image is continuous with pixel ``i`` covering ``[i, i + 1)``, as
for :class:`~hclt_cli.geometry.Box`; a box centre ``cx`` is OpenCV sample position
``cx - 0.5``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from hclt_cli.detectors.base import Detection, Frame, ModelFiles, register
from hclt_cli.detectors.confidence import ScoreScale
from hclt_cli.errors import ConfigError, InputError
from hclt_cli.geometry import Box
from hclt_cli.runtime.config import RuntimeConfig

SCORE_SCALE = ScoreScale(center=2.224, width=0.553)
"""Confidence from the log of the peak-to-sidelobe ratio: the probability that the box
agrees with what the RD would find on the same frame (:mod:`hclt_cli.detectors.confidence`)."""

_MIN_TEMPLATE_SIDE = 16
"""Smallest template side in pixels, for very elongated boxes: below it the Hann window
leaves almost nothing and the PSR exclusion window would cover the whole map."""


@dataclass(frozen=True)
class KCFParams:
    """Tunable values of the FD. The defaults are TPAMI's raw-pixel settings except
    ``interp_factor`` (see there); they were checked on the benchmark sequences, not
    fitted to them: no single change tried moved the score by more than one early
    failure on one sequence does (``docs/design-choices.md``, Porting the detectors)."""

    padding: float = 2.5
    """Side of the search/training patch as a multiple of the box side (TPAMI's
    ``1 + padding`` = 2.5). Larger sees more background, so it learns to reject more
    context and follows faster motion (the filter finds shifts up to about half the
    patch), but boundary effects and clutter grow and the target gets fewer template
    pixels."""

    lambda_: float = 1e-4
    """Ridge-regression regulariser λ (TPAMI eq. 17). Larger smooths the filter and
    lowers the peak on the training patch; tiny values overfit the last patch's noise."""

    sigma: float = 0.2
    """Bandwidth of the Gaussian kernel on window-weighted gray values (TPAMI eq. 31,
    distances divided by the number of pixels). Smaller makes the kernel pickier: sharper
    peaks, lower scores for a target whose appearance changed; larger tends to the
    linear filter (DCF/MOSSE)."""

    output_sigma_factor: float = 0.1
    """Width σ_y of the Gaussian regression target as a fraction of ``sqrt(w·h)`` of
    the target in template pixels (TPAMI: 0.1). Smaller gives sharper, more
    precise peaks that drop faster under motion blur or deformation; larger is more
    tolerant but less exact and more prone to drift onto nearby clutter."""

    interp_factor: float = 0.02
    """Learning rate η of the linear interpolation of both the dual coefficients α̂
    and the template x̂, used by ``update`` when no rate is given. Higher adapts faster
    to appearance change but lets occluders and background into the model; lower is
    steadier but loses a deforming target. TPAMI uses 0.075 for raw pixels; 0.02 (its
    HOG value) scored a little better on the project sequences and suits the closed
    loop, which re-trains the FD from RD boxes and should not let a few FD frames
    overwrite the model."""

    template_size: int = 64
    """Larger side, in pixels, of the template the padded patch is resampled to. The
    cost per call grows with its square; below ~48 small motions and fine texture are
    lost, above ~96 the gain in precision is small for a detector that the RD corrects
    anyway."""

    psr_exclusion: int = 11
    """Side, in template pixels, of the square around the peak left out of the
    sidelobe statistics of the PSR (Bolme et al.'s MOSSE uses 11×11 on 64×64 maps). It
    should cover the main lobe of the response (about 2.5 ``output_sigma`` each side)."""

    def __post_init__(self) -> None:
        side = _MIN_TEMPLATE_SIDE
        checks = {
            "padding > 1": self.padding > 1.0,
            "lambda_ > 0": self.lambda_ > 0.0,
            "sigma > 0": self.sigma > 0.0,
            "output_sigma_factor > 0": self.output_sigma_factor > 0.0,
            "0 <= interp_factor <= 1": 0.0 <= self.interp_factor <= 1.0,
            f"template_size >= {side}": self.template_size >= side,
            f"1 <= psr_exclusion < {side}": 1 <= self.psr_exclusion < side,
        }
        broken = [rule for rule, ok in checks.items() if not ok]
        if broken:
            raise ConfigError(f"kcf parameters: need {', '.join(broken)}")


@dataclass(frozen=True)
class _Grid:
    """What depends only on the template shape: computed once per shape and shared."""

    window: np.ndarray
    """Hann (cosine) window, damping the discontinuities at the borders of the
    cyclically shifted patches (TPAMI's tracking pipeline)."""
    yf: np.ndarray
    """DFT of the Gaussian regression target ``y``, its peak at (0, 0) with
    wrap-around, so that the response's argmax is directly the displacement."""


@lru_cache(maxsize=32)
def _grid(shape: tuple[int, int], output_sigma: float) -> _Grid:
    rows, cols = shape
    window = cv2.createHanningWindow((cols, rows), cv2.CV_32F)
    dy = (np.arange(rows) + rows // 2) % rows - rows // 2
    dx = (np.arange(cols) + cols // 2) % cols - cols // 2
    y = np.exp(-0.5 * (dy[:, None] ** 2 + dx[None, :] ** 2) / output_sigma**2)
    yf = cv2.dft(y.astype(np.float32), flags=cv2.DFT_COMPLEX_OUTPUT)
    window.flags.writeable = False
    yf.flags.writeable = False
    return _Grid(window, yf)


def _template_shape(patch_w: float, patch_h: float, side: int) -> tuple[int, int]:
    """(rows, cols) of the template: larger side ``side``, the box's aspect ratio, even
    sides (cheaper DFTs), at least :data:`_MIN_TEMPLATE_SIDE`."""
    scale = side / max(patch_w, patch_h)

    def fit(n: float) -> int:
        return max(_MIN_TEMPLATE_SIDE, 2 * round(n * scale / 2))

    return fit(patch_h), fit(patch_w)


def _to_complex(spectrum: np.ndarray) -> np.ndarray:
    """View an OpenCV two-channel spectrum ``(h, w, 2)`` as ``complex64`` ``(h, w)``."""
    return spectrum.view(np.complex64)[..., 0]


def _to_opencv(spectrum: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_to_complex`."""
    return spectrum.view(np.float32).reshape(*spectrum.shape, 2)


def _parabolic_offset(left: float, center: float, right: float) -> float:
    """Sub-pixel position of a peak from its sample and its two neighbours: the vertex
    of the parabola through them, within ±0.5 when ``center`` is the maximum."""
    curvature = left - 2.0 * center + right
    return 0.5 * (left - right) / curvature if curvature < 0 else 0.0


class KCF:
    """Kernelized Correlation Filter with a Gaussian kernel on grayscale pixels.

    Training is kernel ridge regression over all cyclic shifts of the patch ``x``,
    solved in the Fourier domain (TPAMI eq. 17): ``α̂ = ŷ / (k̂ˣˣ + λ)``. Detection
    evaluates the regressor at every cyclic shift of the search patch ``z`` at once
    (TPAMI, "fast detection"): ``f(z) = F⁻¹(k̂ˣᶻ ⊙ α̂)``. Both use the Gaussian kernel
    correlation (TPAMI eq. 31),
    ``kˣˣ' = exp(−(‖x‖² + ‖x'‖² − 2 F⁻¹(x̂ ⊙ x̂'*)) / (σ² N))``, whose cross term is one
    ``cv2.mulSpectrums`` with the conjugate. The model (α̂ and
    x̂) is linearly interpolated with rate η, as in TPAMI's tracker.
    """

    name = "kcf"

    def __init__(self, params: KCFParams | None = None) -> None:
        self.params = params or KCFParams()
        self._size: tuple[float, float] | None = None
        self._crop: tuple[int, int] = (0, 0)
        self._halvings = 0
        self._shape: tuple[int, int] = (0, 0)
        self._grid: _Grid | None = None
        self._xf: np.ndarray | None = None
        self._xx = 0.0
        self._alphaf: np.ndarray | None = None

    @property
    def size(self) -> tuple[float, float] | None:
        """(w, h) of the boxes ``detect`` returns: the size last trained."""
        return self._size

    def init(self, frame: Frame, box: Box) -> None:
        """Train a fresh model on ``box``; same as ``update(frame, box, rate=1.0)``."""
        self.update(frame, box, rate=1.0)

    def update(self, frame: Frame, box: Box, rate: float | None = None) -> None:
        """Re-train on the target at ``box`` and blend it into the model.

        ``rate`` is η of the interpolation; ``None`` takes ``params.interp_factor`` and
        ``1.0`` replaces the model outright (which also re-derives the template shape
        from the box's aspect ratio; partial updates keep the shape and resample the
        patch to it). A box of another size than the current one becomes the size that
        ``detect`` returns from now on.
        """
        if not (box.is_finite() and box.w > 0 and box.h > 0):
            raise InputError(f"kcf: cannot train on box {box.as_tuple()}")
        eta = self.params.interp_factor if rate is None else float(rate)
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"kcf: update rate must be in [0, 1], got {rate}")
        if self._alphaf is None:
            eta = 1.0
        grid = self._set_size(box.w, box.h, reshape=eta == 1.0)
        x, _ = self._features(frame, box.center)
        xf = cv2.dft(x, flags=cv2.DFT_COMPLEX_OUTPUT)
        xx = float(cv2.norm(x, cv2.NORM_L2SQR))
        kf = self._kernel_correlation(xf, xx, xf, xx)
        alphaf = _to_complex(grid.yf) / (_to_complex(kf) + self.params.lambda_)
        alphaf = _to_opencv(alphaf)
        if eta == 1.0:
            self._xf, self._alphaf = xf, alphaf
        else:
            assert self._xf is not None and self._alphaf is not None  # eta < 1 only once trained
            self._xf = cv2.addWeighted(self._xf, 1.0 - eta, xf, eta, 0.0)
            self._alphaf = cv2.addWeighted(self._alphaf, 1.0 - eta, alphaf, eta, 0.0)
        # ‖x‖² of the interpolated template, by Parseval (the DFT is unnormalised).
        self._xx = cv2.norm(self._xf, cv2.NORM_L2SQR) / x.size

    def footprint(self, box: Box) -> Box:
        """The image region :meth:`update` on ``box`` reads: the padded crop around its
        centre, widened by the halvings' step (the crop is rounded to a multiple of it,
        :meth:`_set_size`) and by two pixels each way (the bilinear neighbours of the
        crop's sub-pixel shift, :meth:`_span`). The step here is an upper bound: the
        template's sides are at least ``_MIN_TEMPLATE_SIDE``."""
        crop_w, crop_h = self.params.padding * box.w, self.params.padding * box.h
        step = 2 ** max(0, math.floor(math.log2(max(crop_w, crop_h) / _MIN_TEMPLATE_SIDE)))
        return Box.from_center(box.cx, box.cy, crop_w + step + 4, crop_h + step + 4)

    def detect(
        self, frame: Frame, center: tuple[float, float], size: tuple[float, float]
    ) -> Detection:
        """Find the target in the padded patch around ``center``.

        ``size`` is ignored: the FD keeps the size it was last trained at (module
        docstring). The returned box has that size and is centred at the sub-pixel
        response peak; ``score`` is the peak value (about 1 on the training patch),
        ``extras["psr"]`` the peak-to-sidelobe ratio.
        """
        xf, alphaf, trained_size = self._xf, self._alphaf, self._size
        if xf is None or alphaf is None or trained_size is None:
            raise RuntimeError("kcf: detect() before init()")
        t0 = time.perf_counter()
        z, (sx, sy) = self._features(frame, center)
        zf = cv2.dft(z, flags=cv2.DFT_COMPLEX_OUTPUT)
        zz = float(cv2.norm(z, cv2.NORM_L2SQR))
        kzf = self._kernel_correlation(zf, zz, xf, self._xx)
        response = cv2.idft(
            cv2.mulSpectrums(kzf, alphaf, 0), flags=cv2.DFT_SCALE | cv2.DFT_REAL_OUTPUT
        )
        _, peak, _, (col, row) = cv2.minMaxLoc(response)
        dx, dy = self._subpixel_shift(response, row, col)
        w, h = trained_size
        box = Box.from_center(center[0] + dx / sx, center[1] + dy / sy, w, h)
        psr = self._psr(response, row, col, peak)
        evidence = math.log(max(psr, 1e-3))
        return Detection(box, float(peak), SCORE_SCALE(evidence), time_s=time.perf_counter() - t0,
                         extras={"psr": psr, "evidence": evidence})

    def _set_size(self, w: float, h: float, *, reshape: bool) -> _Grid:
        """Adopt a new box size: the image crop it implies and, on a full reset or the
        first training, the template shape and its window and target (returned)."""
        p = self.params
        self._size = (float(w), float(h))
        patch_w, patch_h = p.padding * w, p.padding * h
        if reshape or self._grid is None:
            self._shape = _template_shape(patch_w, patch_h, p.template_size)
            rows, cols = self._shape
            # TPAMI: σ_y = sqrt(w·h)·factor, with the target's size on the template grid.
            output_sigma = math.sqrt(rows * cols) / p.padding * p.output_sigma_factor
            self._grid = _grid(self._shape, output_sigma)
        rows, cols = self._shape
        ratio = min(patch_w / cols, patch_h / rows)
        self._halvings = math.floor(math.log2(ratio)) if ratio >= 2.0 else 0
        step = 2**self._halvings
        self._crop = (step * max(1, round(patch_w / step)), step * max(1, round(patch_h / step)))
        return self._grid

    def _features(
        self, frame: Frame, center: tuple[float, float]
    ) -> tuple[np.ndarray, tuple[float, float]]:
        """The windowed gray template centred at ``center`` and its scale (template
        pixels per image pixel, x and y).

        Only the image region under the crop is converted to gray; ``getRectSubPix``
        takes the crop at sub-pixel accuracy and replicates the border for parts outside
        the image. Large crops are first halved exactly (2×2 averages, the fast path of
        ``INTER_AREA``) and then resized to the template, so that large targets are
        neither aliased nor slow. Features are gray/255 minus the patch mean (the
        raw-pixel feature of TPAMI's code), so that a global brightness change does not
        move the kernel distances; this beat a fixed ``− 0.5`` offset on our sequences.
        """
        crop_w, crop_h = self._crop
        rows, cols = self._shape
        cx, cy = center[0] - 0.5, center[1] - 0.5
        x0, x1 = self._span(cx, crop_w, frame.shape[1])
        y0, y1 = self._span(cy, crop_h, frame.shape[0])
        region = frame[y0:y1, x0:x1]
        if region.ndim == 3:
            region = cv2.cvtColor(region, cv2.COLOR_BGR2GRAY)
        patch = cv2.getRectSubPix(
            region, (crop_w, crop_h), (cx - x0, cy - y0), patchType=cv2.CV_32F
        )
        for _ in range(self._halvings):
            half = (patch.shape[1] // 2, patch.shape[0] // 2)
            patch = cv2.resize(patch, half, interpolation=cv2.INTER_AREA)
        shrink = patch.shape[0] * patch.shape[1] > rows * cols
        interpolation = cv2.INTER_AREA if shrink else cv2.INTER_LINEAR
        # getRectSubPix made it float32 already; asarray only tells the type checker so.
        features = np.asarray(cv2.resize(patch, (cols, rows), interpolation=interpolation), dtype=np.float32)
        features *= 1.0 / 255.0
        features -= cv2.mean(features)[0]
        assert self._grid is not None  # _set_size ran before any crop
        features *= self._grid.window
        return features, (cols / crop_w, rows / crop_h)

    @staticmethod
    def _span(c: float, n: int, limit: int) -> tuple[int, int]:
        """Image index range that holds the ``n`` samples centred at ``c`` plus their
        bilinear neighbours, clipped to the image but never empty (so that a region
        entirely outside still replicates the nearest edge)."""
        first = c - (n - 1) / 2.0
        lo = min(max(math.floor(first), 0), limit - 1)
        hi = min(max(math.floor(first + n - 1) + 2, lo + 1), limit)
        return lo, hi

    def _kernel_correlation(
        self, af: np.ndarray, aa: float, bf: np.ndarray, bb: float
    ) -> np.ndarray:
        """DFT of the Gaussian kernel correlation ``kᵃᵇ`` over all cyclic shifts (TPAMI
        eq. 31), from the spectra ``af``, ``bf`` and squared norms ``aa``, ``bb``.
        ``mulSpectrums(af, bf, conjB=True)`` is ``â ⊙ b̂*``, whose inverse DFT at shift
        ``t`` is ``Σᵤ a(u + t)·b(u)``: peaks sit at the shift of ``a`` relative to ``b``."""
        cross = cv2.idft(
            cv2.mulSpectrums(af, bf, 0, conjB=True), flags=cv2.DFT_SCALE | cv2.DFT_REAL_OUTPUT
        )
        d = aa + bb - 2.0 * cross
        np.maximum(d, 0.0, out=d)
        d *= -1.0 / (self.params.sigma**2 * d.size)
        np.exp(d, out=d)
        return cv2.dft(d, flags=cv2.DFT_COMPLEX_OUTPUT)

    @staticmethod
    def _subpixel_shift(response: np.ndarray, row: int, col: int) -> tuple[float, float]:
        """Displacement (dx, dy) of the peak in template pixels: the cyclic index
        unwrapped to ±half the map, refined by a parabola in each axis so that motion
        is not quantised to the template grid."""
        rows, cols = response.shape
        dx = (col + cols // 2) % cols - cols // 2 + _parabolic_offset(
            response[row, col - 1], response[row, col], response[row, (col + 1) % cols]
        )
        dy = (row + rows // 2) % rows - rows // 2 + _parabolic_offset(
            response[row - 1, col], response[row, col], response[(row + 1) % rows, col]
        )
        return float(dx), float(dy)

    def _psr(self, response: np.ndarray, row: int, col: int, peak: float) -> float:
        """Peak-to-sidelobe ratio ``(peak − mean) / std`` of the response outside a
        ``psr_exclusion``² square around the peak (cyclic), as in MOSSE. High on a
        clean single peak, low on a flat or multi-peaked map."""
        rows, cols = response.shape
        half = self.params.psr_exclusion // 2
        # The excluded square around the peak, wrapped around the map's edges; the sidelobe
        # moments are then the whole map's minus the square's (no mask, no shifted copy).
        near = response.take(np.arange(row - half, row + half + 1) % rows, axis=0).take(
            np.arange(col - half, col + half + 1) % cols, axis=1)
        n = response.size - near.size
        if n <= 1:
            return 0.0
        total, total_sq = float(response.sum()), float(cv2.norm(response, cv2.NORM_L2SQR))
        near_sum, near_sq = float(near.sum()), float(cv2.norm(near, cv2.NORM_L2SQR))
        mean = (total - near_sum) / n
        var = (total_sq - near_sq) / n - mean * mean
        return (peak - mean) / math.sqrt(var) if var > 1e-12 else 0.0


@register("kcf", kind="fd", summary="KCF on grayscale (Henriques et al. 2015), fixed scale: the FD")
def build_kcf(files: ModelFiles | None, runtime: RuntimeConfig) -> KCF:
    """The FD with default :class:`KCFParams`. It needs no model files; its OpenCV
    calls use the process-wide thread budget that ``runtime.apply_opencv()`` sets."""
    return KCF()
