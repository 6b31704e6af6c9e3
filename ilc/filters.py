"""Learning filters of Chen & Moore's LSI²-ILC and their frequency responses.

What is here (time is axis 0 unless ``axis`` says otherwise; ``dt`` is the sampling period in s):

* :func:`lsi2` -- the discrete local symmetrical double integration, eq. (4):
  ``(1/(2M+1)²) Σ_{m=-M..M} Σ_{j=m-M..m+M} u(k+j)``, i.e. a triangular kernel of length 4M+1,
  which is exactly one forward-backward pass of a centred boxcar of length N = 2M+1.
* :func:`local_integration` -- the single local symmetrical integration (boxcar of length 2M+1),
  the filter behind Remark 3.1's H'.
* :func:`boxcar_filtfilt` -- the paper's own implementation (Sec. 4): MATLAB-style ``filtfilt`` with
  ``b = ones(N)/N, a = 1``, applied ``passes`` times (the paper used two).
* :func:`advance` -- the non-causal phase advance used in Sec. 4 (40 steps).
* :func:`H`, :func:`H_single` -- the continuous-time responses of eq. (8) and Remark 3.1, and
  :func:`boxcar_response`, :func:`lsi2_response`, :func:`frequency_response` -- the exact responses of
  the discrete filters, for design and tests.

Edge policy (the first and last 2M samples)
-------------------------------------------
Eq. (4) needs samples up to 2M before the first and after the last one. ``lsi2`` and
``local_integration`` offer two policies; the default is ``edge="odd"``:

``"odd"`` (default): point reflection about the end sample, ``u(-j) = 2u(0) - u(j)`` (and likewise at
the end). This is what MATLAB's ``filtfilt`` -- the paper's implementation -- and scipy's ``filtfilt``
do, so ``lsi2(u, M)`` equals ``boxcar_filtfilt(u, 2M+1, passes=1)`` to rounding *everywhere*, ends
included, and the "eq4" and "filtfilt" variants of the law differ only in the number of passes. It
reproduces constants *and straight lines* exactly: on a 30 s pass where u_fb is nonzero and sloping at
t = 30 s, the end of the update keeps both level and slope -- no spurious edge transient and no edge
time shift. The price: the smoothing fades out towards the end sample (``out[0] == u[0]``), so noise
in the first and last few samples is passed unattenuated, and the output is not bounded by max|u|
(at most 3·max|u|).

``"renormalise"``: the kernel is truncated to the available samples and re-scaled to unit sum (an
edge-truncated weighted average). DC gain is 1 everywhere (a constant stays constant), the output is a
convex combination of the input (bounded by max|u|, noise always attenuated), but near the ends the
average is one-sided: a ramp is biased by about its slope times 2M/3 samples at the end sample.

Neither zero-padding (pulls a nonzero end value towards 0: a spurious edge transient that the ILC
would then learn) nor "no output at the ends" is offered.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.ndimage
import scipy.signal
import scipy.special
from numpy.typing import ArrayLike

from ._util import as_signal, check_choice, check_dt, check_int, check_real

__all__ = [
    "Edge",
    "lsi2",
    "local_integration",
    "boxcar_filtfilt",
    "advance",
    "H",
    "H_single",
    "lsi2_kernel",
    "boxcar_kernel",
    "boxcar_response",
    "lsi2_response",
    "frequency_response",
]

Edge = Literal["odd", "renormalise"]
EDGES: tuple[str, ...] = ("odd", "renormalise")


# --------------------------------------------------------------------------------------------
# kernels
# --------------------------------------------------------------------------------------------
def boxcar_kernel(N: int) -> np.ndarray:
    """The moving-average kernel ``ones(N)/N`` (unit DC gain)."""
    N = check_int(N, "N", low=1)
    return np.full(N, 1.0 / N)


def lsi2_kernel(M: int) -> np.ndarray:
    """The eq. (4) kernel: weight ``(2M+1-|j|)/(2M+1)²`` on u(k+j), |j| <= 2M (length 4M+1).

    Counting, for each offset j, the m in [-M, M] with |j-m| <= M gives 2M+1-|j| terms: the double sum
    of eq. (4) is the boxcar of length 2M+1 convolved with itself.
    """
    M = check_int(M, "M", low=0)
    box = boxcar_kernel(2 * M + 1)
    return np.convolve(box, box)


# --------------------------------------------------------------------------------------------
# filters
# --------------------------------------------------------------------------------------------
def _symmetric_fir(u: ArrayLike, kernel: np.ndarray, axis: int, edge: str, what: str) -> np.ndarray:
    """Apply a centred, symmetric, odd-length FIR ``kernel`` along ``axis`` with the given edge policy."""
    check_choice(edge, "edge", EDGES)
    x = np.moveaxis(as_signal(u), axis, 0)
    n = x.shape[0]
    half = (kernel.size - 1) // 2
    if half == 0:
        return np.moveaxis(x.copy(), 0, axis)
    if edge == "odd":
        if half > n - 1:
            raise ValueError(
                f"{what}: the kernel reaches {half} samples beyond each end, but odd reflection of a "
                f"signal of n={n} samples can supply at most n-1={n - 1}; use a smaller M or "
                f"edge='renormalise'"
            )
        # point reflection about the end samples keeps constants and straight lines intact
        left = 2.0 * x[:1] - x[half:0:-1]
        right = 2.0 * x[-1:] - x[-2 : -half - 2 : -1]
        padded = np.concatenate([left, x, right], axis=0)
        out = scipy.ndimage.convolve1d(padded, kernel, axis=0, mode="constant", cval=0.0)[half : half + n]
    else:
        # zero outside the signal, then divide by the kernel mass that fell inside: the truncated,
        # re-normalised average (unit DC gain at every sample)
        num = scipy.ndimage.convolve1d(x, kernel, axis=0, mode="constant", cval=0.0)
        mass = scipy.ndimage.convolve1d(np.ones(n), kernel, mode="constant", cval=0.0)
        out = num / mass.reshape((n,) + (1,) * (x.ndim - 1))
    return np.moveaxis(out, 0, axis)


def lsi2(u: ArrayLike, M: int, axis: int = 0, edge: Edge = "odd") -> np.ndarray:
    """Local symmetrical double integration of ``u`` over ±M samples, eq. (4) (T_L = M·dt).

    Returns a new float array of ``u``'s shape. ``M = 0`` returns a copy of ``u``. The frequency
    response away from the ends is ``lsi2_response(ω, M, dt)`` ≈ ``H(ω, M·dt)``.

    Edges: see the module docstring. With ``edge="odd"`` (default) M must satisfy 2M <= n-1
    (2M+1 <= n); with ``edge="renormalise"`` any M works (for 4M+1 > n every output sample is a
    weighted average of the whole signal).
    """
    M = check_int(M, "M", low=0)
    return _symmetric_fir(u, lsi2_kernel(M), axis, edge, f"lsi2 with M={M}")


def local_integration(u: ArrayLike, M: int, axis: int = 0, edge: Edge = "odd") -> np.ndarray:
    """Single local symmetrical integration (centred boxcar of length 2M+1): H'(ω, M·dt) of Remark 3.1.

    Same edge policy as :func:`lsi2`; with ``edge="odd"`` M must satisfy M <= n-1.
    """
    M = check_int(M, "M", low=0)
    return _symmetric_fir(u, boxcar_kernel(2 * M + 1), axis, edge, f"local_integration with M={M}")


def boxcar_filtfilt(u: ArrayLike, N: int, passes: int = 2, axis: int = 0) -> np.ndarray:
    """The paper's realisation of LSI² (Sec. 4): ``filtfilt(ones(N)/N, 1, u)`` applied ``passes`` times.

    One pass is a forward and a backward boxcar of length N (zero phase, response
    ``boxcar_response(ω, N, dt)²``); the paper applied it twice (response to the 4th power, ≈ H²).
    For odd N = 2M+1 one pass equals :func:`lsi2` ``(u, M)`` everywhere; N may also be even (the
    paper's N = 60), which eq. (4) cannot express.

    Padding: ``scipy.signal.filtfilt`` with ``padtype="odd"`` and ``padlen = 3(N-1)`` -- MATLAB's
    ``filtfilt`` reflection and length (``nfact = 3*(nfilt-1)``), i.e. what the paper's MATLAB code
    did. For this FIR filter any ``padlen >= N-1`` gives the same output (the initial-condition
    transient dies inside the padding), so on a short signal padlen is cut to n-1; N <= n is required.
    """
    N = check_int(N, "N", low=1)
    passes = check_int(passes, "passes", low=0)
    x = as_signal(u)
    n = x.shape[axis]
    if N > n:
        raise ValueError(f"N={N} must be at most the number of samples n={n}")
    if N == 1:
        return x.copy()
    b = boxcar_kernel(N)
    padlen = min(3 * (N - 1), n - 1)
    for _ in range(passes):
        x = scipy.signal.filtfilt(b, [1.0], x, axis=axis, padtype="odd", padlen=padlen)
    return x.copy() if passes == 0 else x


def advance(u: ArrayLike, steps: int, axis: int = 0) -> np.ndarray:
    """Phase advance by ``steps`` samples: ``out[k] = u[k + steps]``.

    Past the end the last sample is held (``out[k] = u[n-1]`` for ``k >= n - steps``): the stored
    signal has nothing later, and holding keeps a nonzero end level instead of inventing a step to 0.
    A negative ``steps`` delays instead, holding the first sample.
    """
    steps = check_int(steps, "steps", low=-np.inf)
    x = as_signal(u)
    n = x.shape[axis]
    idx = np.clip(np.arange(n) + steps, 0, n - 1)
    return np.take(x, idx, axis=axis)


# --------------------------------------------------------------------------------------------
# frequency responses
# --------------------------------------------------------------------------------------------
def _t_l(t_l: ArrayLike) -> np.ndarray:
    return np.asarray(check_real(np.ravel(t_l), "t_l", low=0.0)).reshape(np.shape(t_l))


def H_single(omega: ArrayLike, t_l: ArrayLike) -> np.ndarray:
    """H'(ω, T_L) = sin(ωT_L)/(ωT_L) (Remark 3.1), with the limit 1 at ωT_L = 0. Broadcasts."""
    x = np.asarray(omega, dtype=float) * _t_l(t_l)
    return np.sinc(x / np.pi)  # np.sinc(z) = sin(πz)/(πz), 1 at z = 0


def H(omega: ArrayLike, t_l: ArrayLike) -> np.ndarray:
    """H(ω, T_L) = sin²(ωT_L)/(ωT_L)² of eq. (8), the LSI² response, with the limit 1 at ωT_L = 0."""
    return H_single(omega, t_l) ** 2


def boxcar_response(omega: ArrayLike, N: int, dt: float = 0.01) -> np.ndarray:
    """Exact response of the centred boxcar of length N: sin(Nωdt/2)/(N sin(ωdt/2)) (real; zero phase).

    For an even N there is no centre sample: the value is then the signed amplitude (the response
    up to a half-sample delay), whose square is exactly the response of one forward-backward pass of
    :func:`boxcar_filtfilt`. ``boxcar_response(ω, 2M+1, dt)`` is the response of
    :func:`local_integration` ≈ ``H_single(ω, M·dt)``.
    """
    N = check_int(N, "N", low=1)
    dt = check_dt(dt)
    return scipy.special.diric(np.asarray(omega, dtype=float) * dt, N)


def lsi2_response(omega: ArrayLike, M: int, dt: float = 0.01) -> np.ndarray:
    """Exact response of eq. (4): (sin((2M+1)ωdt/2)/((2M+1) sin(ωdt/2)))² ≈ H(ω, M·dt)."""
    M = check_int(M, "M", low=0)
    return boxcar_response(omega, 2 * M + 1, dt) ** 2


def frequency_response(kernel: ArrayLike, omega: ArrayLike, dt: float = 0.01) -> np.ndarray:
    """DTFT of a centred FIR kernel: Σ_j w_j e^{-jω(j-c)dt}, c = (len-1)/2 (complex array).

    For a symmetric kernel the result is real up to rounding (zero phase).
    """
    w = np.asarray(kernel, dtype=float).ravel()
    dt = check_dt(dt)
    offsets = (np.arange(w.size) - (w.size - 1) / 2.0) * dt
    om = np.asarray(omega, dtype=float)
    return np.exp(-1j * om[..., None] * offsets) @ w
