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

Edge policy (the first and last samples)
----------------------------------------
Eq. (4) needs samples up to 2M before the first and after the last one. Three policies; the
filters' default is ``edge="odd"``:

``"odd"`` (default, the paper's): point reflection about the end sample, ``u(-j) = 2u(0) - u(j)``
(and likewise at the end). This is what MATLAB's ``filtfilt`` -- the paper's implementation -- and
scipy's ``filtfilt`` do, so ``lsi2(u, M)`` equals ``boxcar_filtfilt(u, 2M+1, passes=1)`` to rounding
*everywhere*, ends included, and the "eq4" and "filtfilt" variants of the law differ only in the
number of passes. It reproduces constants *and straight lines* exactly. The price: the end sample
is the pivot of the reflection, so ``out[0] == u[0]``: noise in the first and last samples passes
unattenuated (noise gain ≈ 1 at the end sample against ≈ 0.09 inside for the paper's N = 60 twice),
and the output is not bounded by max|u| (at most 3·max|u|).

``"fitted"``: point reflection about the end value of the least-squares straight line through the
last (first) ``min(4N - 3, n)`` samples -- the support of two forward-backward passes of the boxcar
of length N (N = 2M+1 for eq. (4)). Constants and straight lines are still reproduced exactly (the
fitted line *is* the signal then), but the pivot is now an average, so white noise is attenuated at
the ends too: for the paper's N = 60 twice, the largest noise gain is 1.5x the interior's instead
of 11x (``tests/ilc/test_ilc_filters.py`` measures it). This is the learning loop's default end
treatment (see :mod:`ilc.driver`), because the phase advance holds the last filtered sample over
the last ``advance`` samples and the ILC integrates it every trial.

``"renormalise"``: the kernel is truncated to the available samples and re-scaled to unit sum (an
edge-truncated weighted average). DC gain is 1 everywhere (a constant stays constant), the output is a
convex combination of the input (bounded by max|u|, noise always attenuated), but near the ends the
average is one-sided: a ramp is biased by about its slope times 2M/3 samples at the end sample.

Neither zero-padding (pulls a nonzero end value towards 0: a spurious edge transient that the ILC
would then learn) nor "no output at the ends" is offered.

Cost: the boxcar passes (and so eq. (4) with a reflecting edge) run as differences of cumulative
sums, O(n) whatever N: a 3001-sample, 3-axis signal costs the same at T_L = 0.1 s and 1 s.

T_L and the filter lengths: M = round(T_L/dt) (:func:`samples`), and the paper's boxcar length
N = round(2 T_L/dt) + 1 (:func:`boxcar_length`), whose inverse is T_L = (N - 1) dt / 2
(:func:`boxcar_t_l`); the one place where these conversions are written.
"""

from __future__ import annotations

from typing import Literal

import numba
import numpy as np
import scipy.ndimage
import scipy.special
from numpy.typing import ArrayLike

from ._util import as_signal, check_choice, check_dt, check_int, check_real

__all__ = [
    "Edge",
    "EDGES",
    "samples",
    "boxcar_length",
    "boxcar_t_l",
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

Edge = Literal["odd", "fitted", "renormalise"]
EDGES: tuple[str, ...] = ("odd", "fitted", "renormalise")


# --------------------------------------------------------------------------------------------
# T_L <-> samples
# --------------------------------------------------------------------------------------------
def samples(t_l: float, dt: float = 0.01) -> int:
    """M = T_L/T_s rounded to the nearest sample (eq. (4): T_L/T_s = M); T_L finite and >= 0.

    A tie goes to the even M (``np.rint``): T_L = 0.005 s at dt = 0.01 s is M = 0, the plain update."""
    return int(np.rint(float(check_real(t_l, "t_l", low=0.0)) / check_dt(dt)))


def boxcar_length(t_l: float, dt: float = 0.01) -> int:
    """The paper's boxcar length for a half-width T_L: N = round(2 T_L/dt) + 1 (N = 2M+1 on whole
    samples; the paper's N = 60 is T_L = 0.295 s); T_L finite and >= 0."""
    return int(np.rint(2.0 * float(check_real(t_l, "t_l", low=0.0)) / check_dt(dt))) + 1


def boxcar_t_l(N: int, dt: float = 0.01) -> float:
    """The half-width T_L [s] of a boxcar of N samples, (N - 1) dt / 2: the inverse of :func:`boxcar_length`."""
    return (check_int(N, "N", low=1) - 1) * check_dt(dt) / 2.0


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
# The boxcar passes run in numba: a trial step filters 3 axes (a batched step 3 per environment)
# of a few thousand samples, where numpy's per-call overhead of a dozen small array operations cost
# more than the arithmetic. Compiled without fastmath, the sums run in numpy's order (bit for bit the
# same cumulative sums). nogil: environments stepped on threads filter in parallel.
_JIT = dict(cache=True, nogil=True, error_model="numpy")


@numba.njit(**_JIT)
def _pivots(x: np.ndarray, fitted: bool, support: int) -> tuple[float, float]:
    """The values a reflecting edge pivots about at the first and the last sample of the row ``x``.

    ``fitted=False`` ("odd"): the end samples themselves. ``fitted=True``: the end values of the
    least-squares lines through the first and the last ``min(support, n)`` samples.
    """
    n = x.shape[0]
    if not fitted:
        return x[0], x[n - 1]
    w = min(support, n)
    c = (w - 1) / 2.0
    tt = w * (w * w - 1.0) / 12.0  # Σ (i - c)², i = 0 .. w-1
    m0 = s0 = m1 = s1 = 0.0
    for i in range(w):
        t = i - c
        m0 += x[i]
        s0 += x[i] * t
        m1 += x[n - w + i]
        s1 += x[n - w + i] * t
    m0 /= w
    m1 /= w
    if tt > 0.0:
        s0 /= tt
        s1 /= tt
    return m0 - s0 * c, m1 + s1 * c


@numba.njit(**_JIT)
def _boxcar_pass_row(x: np.ndarray, N: int, fitted: bool, ext: np.ndarray, fwd: np.ndarray,
                     out: np.ndarray) -> None:
    """One forward-backward pass of the length-N boxcar over the row ``x`` (n,), into ``out`` (n,).

    Equals ``scipy.signal.filtfilt(ones(N)/N, 1, x, padtype="odd")`` (for ``fitted=False``) to
    rounding, in O(n): the signal is point-reflected by N-1 samples at each end (enough: the forward
    pass reaches N-1 back, the backward pass N-1 ahead, so filtfilt's longer padding and its initial
    conditions never reach the kept samples), and both moving sums are differences of cumulative
    sums. The first sample is taken out first so that the sums stay small (rounding ~1e-15
    relative). ``ext`` (>= n + 2(N-1)) and ``fwd`` (>= n + N-1) are scratch.
    """
    n = x.shape[0]
    if N == 1:
        out[:n] = x
        return
    half = N - 1
    p0, p1 = _pivots(x, fitted, 4 * N - 3)  # the support of two passes
    level = x[0]  # a unit-DC-gain filter: taken out here, added back at the end
    acc = 0.0
    for j in range(half):  # ext = [2 p0 - x[half..1], x, 2 p1 - x[n-2..n-1-half]] - level, summed up
        acc += 2.0 * p0 - x[half - j] - level
        ext[j] = acc
    for i in range(n):
        acc += x[i] - level
        ext[half + i] = acc
    for j in range(half):
        acc += 2.0 * p1 - x[n - 2 - j] - level
        ext[half + n + j] = acc
    acc = 0.0
    for m in range(n + half):  # N x the causal average at ext samples N-1 .., summed up
        acc += ext[half + m] - ext[m - 1] if m > 0 else ext[half]
        fwd[m] = acc
    scale = 1.0 / (N * N)
    out[0] = fwd[half] * scale + level  # N² x the anti-causal average of the forward pass
    for i in range(1, n):
        out[i] = (fwd[half + i] - fwd[i - 1]) * scale + level


@numba.njit(**_JIT)
def _boxcar_filtfilt_row(x: np.ndarray, N: int, passes: int, fitted: bool, ext: np.ndarray, fwd: np.ndarray,
                         tmp: np.ndarray, out: np.ndarray) -> None:
    """``passes`` forward-backward boxcar passes of the row ``x`` into ``out`` (``tmp``: (n,) scratch)."""
    if passes == 0:
        out[:] = x
        return
    src = x
    for p in range(passes):
        # the last pass lands in out; the ones before alternate so that no pass reads what it writes
        dst = out if (passes - 1 - p) % 2 == 0 else tmp
        _boxcar_pass_row(src, N, fitted, ext, fwd, dst)
        src = dst


@numba.njit(**_JIT)
def _boxcar_rows(x: np.ndarray, N: np.ndarray, passes: int, fitted: bool) -> np.ndarray:
    """Every row of ``x`` (k, n) filtered with its own boxcar length ``N[r]`` (a new (k, n) array)."""
    k, n = x.shape
    out = np.empty((k, n))
    longest = 1
    for r in range(k):
        longest = max(longest, N[r])
    ext, fwd, tmp = np.empty(n + 2 * (longest - 1)), np.empty(n + longest - 1), np.empty(n)
    for r in range(k):
        _boxcar_filtfilt_row(x[r], N[r], passes, fitted, ext, fwd, tmp, out[r])
    return out


def _end_pivots(x: np.ndarray, edge: str, support: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_pivots` of every row of ``x`` (k, n), as two (k, 1) columns."""
    ends = np.array([_pivots(row, edge == "fitted", support) for row in x]).reshape(-1, 2)
    return ends[:, :1], ends[:, 1:]


def _reflect(x: np.ndarray, half: int, pivots: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Rows ``x`` (k, n) extended by ``half`` samples at each end, point-reflected about the pivots."""
    left = 2.0 * pivots[0] - x[:, half:0:-1]
    right = 2.0 * pivots[1] - x[:, -2 : -half - 2 : -1]
    return np.concatenate([left, x, right], axis=1)


def _along(u: ArrayLike, axis: int) -> np.ndarray:
    """``u`` as a float array with at least one sample along ``axis``, or a ValueError saying which."""
    x = as_signal(u)
    if isinstance(axis, bool) or not isinstance(axis, (int, np.integer)) or not -x.ndim <= axis < x.ndim:
        raise ValueError(f"axis={axis!r} is out of range for a signal of {x.ndim} dimension(s)")
    if x.shape[axis] == 0:
        raise ValueError(f"the signal has no samples along axis {axis}")
    return x


def _rows(u: ArrayLike, axis: int) -> tuple[np.ndarray, tuple[int, ...]]:
    """``u`` with ``axis`` moved last and flattened to contiguous rows (k, n); also the moved shape."""
    x = np.moveaxis(_along(u, axis), axis, -1)
    return np.ascontiguousarray(x.reshape(-1, x.shape[-1])), x.shape


def _unrows(rows: np.ndarray, shape: tuple[int, ...], axis: int) -> np.ndarray:
    return np.moveaxis(rows.reshape(shape), -1, axis)


def _check_reflection(edge: str, reach: int, n: int, what: str) -> None:
    if edge != "renormalise" and reach > n - 1:
        raise ValueError(
            f"{what}: the kernel reaches {reach} samples beyond each end, but a reflecting edge on a "
            f"signal of n={n} samples can supply at most n-1={n - 1}; use a smaller M or "
            f"edge='renormalise'"
        )


def _symmetric_fir(u: ArrayLike, kernel: np.ndarray, axis: int, edge: str, what: str) -> np.ndarray:
    """Apply a centred, symmetric, odd-length FIR ``kernel`` along ``axis`` with the given edge policy."""
    check_choice(edge, "edge", EDGES)
    x, shape = _rows(u, axis)
    n = x.shape[1]
    half = (kernel.size - 1) // 2
    if half == 0:
        return _unrows(x.copy(), shape, axis)
    _check_reflection(edge, half, n, what)
    if edge != "renormalise":
        padded = _reflect(x, half, _end_pivots(x, edge, 2 * kernel.size - 1))
        out = scipy.ndimage.convolve1d(padded, kernel, axis=1, mode="constant", cval=0.0)[:, half : half + n]
    else:
        # zero outside the signal, then divide by the kernel mass that fell inside: the truncated,
        # re-normalised average (unit DC gain at every sample)
        num = scipy.ndimage.convolve1d(x, kernel, axis=1, mode="constant", cval=0.0)
        mass = scipy.ndimage.convolve1d(np.ones(n), kernel, mode="constant", cval=0.0)
        out = num / mass
    return _unrows(out, shape, axis)


def _boxcar_passes(u: ArrayLike, N: int, passes: int, axis: int, edge: str) -> np.ndarray:
    """``passes`` forward-backward boxcar passes of length N along ``axis`` (reflecting edges, O(n))."""
    rows, shape = _rows(u, axis)
    out = _boxcar_rows(rows, np.full(rows.shape[0], N, dtype=np.int64), passes, edge == "fitted")
    return _unrows(out, shape, axis)


def lsi2(u: ArrayLike, M: int, axis: int = 0, edge: Edge = "odd") -> np.ndarray:
    """Local symmetrical double integration of ``u`` over ±M samples, eq. (4) (T_L = M·dt).

    Returns a new float array of ``u``'s shape. ``M = 0`` returns a copy of ``u``. The frequency
    response away from the ends is ``lsi2_response(ω, M, dt)`` ≈ ``H(ω, M·dt)``.

    Edges: see the module docstring. With a reflecting edge (``"odd"``, default, or ``"fitted"``) M
    must satisfy 2M <= n-1 (2M+1 <= n); with ``edge="renormalise"`` any M works (for 4M+1 > n every output sample is a
    weighted average of the whole signal).
    """
    M = check_int(M, "M", low=0)
    check_choice(edge, "edge", EDGES)
    if edge == "renormalise":
        return _symmetric_fir(u, lsi2_kernel(M), axis, edge, f"lsi2 with M={M}")
    # one forward-backward pass of the length-2M+1 boxcar *is* eq. (4) (reflecting edges included)
    x = _along(u, axis)
    _check_reflection(edge, 2 * M, x.shape[axis], f"lsi2 with M={M}")
    return _boxcar_passes(x, 2 * M + 1, 1, axis, edge)


def local_integration(u: ArrayLike, M: int, axis: int = 0, edge: Edge = "odd") -> np.ndarray:
    """Single local symmetrical integration (centred boxcar of length 2M+1): H'(ω, M·dt) of Remark 3.1.

    Same edge policy as :func:`lsi2`; with a reflecting edge M must satisfy M <= n-1.
    """
    M = check_int(M, "M", low=0)
    return _symmetric_fir(u, boxcar_kernel(2 * M + 1), axis, edge, f"local_integration with M={M}")


def boxcar_filtfilt(u: ArrayLike, N: int, passes: int = 2, axis: int = 0, edge: Edge = "odd") -> np.ndarray:
    """The paper's realisation of LSI² (Sec. 4): ``filtfilt(ones(N)/N, 1, u)`` applied ``passes`` times.

    One pass is a forward and a backward boxcar of length N (zero phase, response
    ``boxcar_response(ω, N, dt)²``); the paper applied it twice (response to the 4th power, ≈ H²).
    For odd N = 2M+1 one pass equals :func:`lsi2` ``(u, M)`` everywhere; N may also be even (the
    paper's N = 60), which eq. (4) cannot express.

    Edges: ``"odd"`` (default) is MATLAB's and scipy's ``filtfilt`` (``padtype="odd"``): with it the
    result equals ``scipy.signal.filtfilt(b, 1, u, padtype="odd", padlen=min(3(N-1), n-1))`` -- the
    paper's MATLAB code -- to rounding (for this FIR filter any padlen >= N-1 gives the same output).
    ``"fitted"`` pivots the reflection about fitted end values (module docstring). N <= n is
    required. The cost is O(n), independent of N (cumulative sums; no ``lfilter_zi`` solve).
    """
    N = check_int(N, "N", low=1)
    passes = check_int(passes, "passes", low=0)
    check_choice(edge, "edge", ("odd", "fitted"))
    x = _along(u, axis)
    n = x.shape[axis]
    if N > n:
        raise ValueError(f"N={N} must be at most the number of samples n={n}")
    return _boxcar_passes(x, N, passes, axis, edge)


def advance(u: ArrayLike, steps: int, axis: int = 0) -> np.ndarray:
    """Phase advance by ``steps`` samples: ``out[k] = u[k + steps]``.

    Past the end the last sample is held (``out[k] = u[n-1]`` for ``k >= n - steps``): the stored
    signal has nothing later, and holding keeps a nonzero end level instead of inventing a step to 0.
    A negative ``steps`` delays instead, holding the first sample.
    """
    steps = steps if type(steps) is int else check_int(steps, "steps", low=-np.inf)  # hot path: skip for ints
    x = _along(u, axis)
    x = x if axis == 0 else np.moveaxis(x, axis, 0)
    n = x.shape[0]
    out = np.empty_like(x)
    k = min(abs(steps), n)
    if steps >= 0:
        out[: n - k] = x[k:]
        out[n - k :] = x[-1]
    else:
        out[k:] = x[: n - k]
        out[:k] = x[0]
    return out if axis == 0 else np.moveaxis(out, 0, axis)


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
    """Exact response of eq. (4): (sin((2M+1)ωdt/2)/((2M+1) sin(ωdt/2)))² ≈ H(ω, M·dt).

    Closer still is H(ω, (M + ½)·dt): the 2M+1 samples of the boxcar span (2M+1)·dt, half a sample
    more than the paper's T_L = M·dt on each side. The design formulas (``ilc.design``) take the
    paper's convention, so the realised half-energy point sits at about M/(M + ½) of the designed
    one: 0.70 of it for M = 1, 0.91 for M = 5, 0.98 for M = 30."""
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
