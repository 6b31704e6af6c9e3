"""Analysis and design formulas of Chen & Moore, Sec. 3, plus a G_c estimate from recorded trials.

* :func:`convergence_rate` -- ρ(ω, γ, T_L) = |1 - γ H(ω, T_L) G_c(jω)|, eq. (6).
* :func:`lsi2_bandwidth_root`, :func:`t_l_from_bandwidth` -- eq. (12)-(14): ω·T_L = x* with
  (sin x*/x*)² = √2/2, x* = 1.0019 (the paper rounds to 1.002).
* :func:`dominant_frequency`, :func:`omega_c_from_feedback` -- the "alternative practical design
  procedure": ω_c' a little above the DFT magnitude peak of the first trial's feedback.
* :func:`gamma_optimal` (eq. (16)/(17)), :func:`gamma_bound` (eq. (18)), :func:`speed_limit` (eq. (20)).
* :func:`estimate_G_c` -- G_c(jω) from two recorded trials with different feedforward (eq. (9)).
* :func:`identify_impulse_response` -- the same relation fitted in the time domain as a causal FIR
  model of G_c (an :class:`ImpulseModel`), the lifted model used by :class:`ilc.laws.NormOptimal`.

Frequencies ω are in rad/s, T_L in seconds, dt the sampling period in seconds. G_c is the closed-loop
transfer function C G/(1 + C G); the paper writes its polar form as "G(jω) = A(ω)e^{jθ(ω)}" in
eq. (15)-(20), but the quantity in eq. (6) that is being minimised is G_c, so A and θ here are the
magnitude and phase of G_c.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import scipy.fft
import scipy.linalg
import scipy.ndimage
import scipy.optimize
import scipy.signal
from numpy.typing import ArrayLike

from ._util import as_columns, check_choice, check_dt, check_int, check_real, complex_at
from .filters import H

__all__ = [
    "convergence_rate",
    "lsi2_bandwidth_root",
    "t_l_from_bandwidth",
    "dominant_frequency",
    "omega_c_from_feedback",
    "gamma_optimal",
    "gamma_bound",
    "speed_limit",
    "estimate_G_c",
    "GcEstimate",
    "ImpulseModel",
    "identify_impulse_response",
    "DEFAULT_MARGIN",
]

DEFAULT_MARGIN = 1.5
"""ω_c' / ω_peak. With T_L = x*/ω_c' the peak itself is learned with H(ω_peak) = (sin(x*/1.5)/(x*/1.5))²
≈ 0.86 (−0.65 dB), while everything above ω_c' is attenuated by at least half in energy; 1.2 would
give 0.79, 2.0 would give 0.92 but leave twice the bandwidth in the memory."""


def convergence_rate(
    omega: ArrayLike,
    gamma: float | ArrayLike,
    t_l: float,
    G_c: ArrayLike | Callable[[np.ndarray], ArrayLike],
    *,
    advance: int = 0,
    dt: float = 0.01,
    response: ArrayLike | Callable[[np.ndarray], ArrayLike] | None = None,
) -> np.ndarray:
    """ρ(ω) = |1 - γ L(ω) G_c(jω)| with L = H(ω, T_L) (eq. (6)); ρ < 1 means the ω component shrinks.

    ``G_c`` is an array of complex values at ``omega`` or a callable of ω (rad/s). ``advance``
    (samples) multiplies L by e^{jω·advance·dt}, the phase lead of the non-causal shift of Sec. 4.
    ``response`` replaces H(ω, T_L) by another learning-filter response (an array at ``omega`` or a
    callable), e.g. the exact discrete ``lsi2_response(ω, M, dt)`` or ``H**2`` for two passes; a
    complex one (``ilc.frequency_response`` of a non-symmetric kernel) keeps its phase. ``gamma``
    is one value or one per axis, the last axis: then pass ``omega[:, None]`` and a G_c of
    ``(n_freq, n_axes)``, as ``estimate_G_c`` gives it.
    """
    om = np.asarray(omega, dtype=float)
    gamma_arr = check_real(gamma, "gamma")
    gamma = gamma_arr.item() if gamma_arr.ndim == 0 else complex_at(gamma_arr, om, "gamma").real
    g = complex_at(G_c(om) if callable(G_c) else G_c, om, "G_c")
    if response is None:
        L = H(om, t_l)
    else:  # complex, so that a non-symmetric filter's phase counts (a symmetric one's is real)
        L = complex_at(response(om) if callable(response) else response, om, "response")
    if advance:
        L = L * np.exp(1j * om * check_int(advance, "advance", low=-np.inf) * check_dt(dt))
    return np.abs(1.0 - gamma * L * g)


def lsi2_bandwidth_root(passes: int = 1) -> float:
    """x* with H(x*)^passes = √2/2, i.e. sin(x)/x = (√2/2)^(1/(2·passes)) -- eq. (12)-(13).

    For one pass (eq. (4)) x* = 1.0019 (the paper rounds it to 1.002). For the paper's two
    ``filtfilt`` passes (response ≈ H²) the half-energy point sits lower, x* ≈ 0.715. Solved with
    ``scipy.optimize.brentq`` on (0, π), where sin(x)/x falls monotonically from 1 to 0.
    """
    passes = check_int(passes, "passes", low=1)
    target = (math.sqrt(2.0) / 2.0) ** (1.0 / (2 * passes))
    return float(scipy.optimize.brentq(lambda x: math.sin(x) / x - target, 1e-9, math.pi, xtol=1e-14))


def t_l_from_bandwidth(omega: ArrayLike, passes: int = 1) -> np.ndarray:
    """T_L = x*/ω (eq. (14) at equality): the T_L whose LSI² response is at half energy at ω.

    Read with ω = ω_d, the band of the desired motion, eq. (12) asks that ω_d keep at least half its
    energy, which makes x*/ω_d the *largest* admissible T_L; the paper writes (14) as T_L >= x*/ω,
    which is the reading with ω = ω_c' as the filter cut-off: everything above ω_c' is attenuated
    at least by half. Both readings meet at equality, which is what this returns (per entry of ω).
    """
    om = check_real(np.ravel(omega), "omega", low=0.0, low_open=True).reshape(np.shape(omega))
    return lsi2_bandwidth_root(passes) / om


def _smooth_length(m: int) -> int:
    """The smallest 2^a·3^b >= m: FFT lengths that are fast in pocketfft (5-smooth ones such as
    12150, which ``scipy.fft.next_fast_len`` picks for 4 × 3001, measured 2x slower than 12288)."""
    best = 1 << max(m - 1, 0).bit_length()
    power3 = 1
    while power3 < best:
        candidate = power3 << max((m - 1) // power3, 0).bit_length()
        best = min(best, candidate)
        power3 *= 3
    return best


def dominant_frequency(
    u_fb: ArrayLike,
    dt: float = 0.01,
    *,
    detrend: Literal["constant", "linear"] = "constant",
    pad_factor: int = 8,
    refine: bool = False,
    single: bool = False,
    axis: int = 0,
) -> np.ndarray:
    """Frequency (rad/s) of the DFT magnitude peak of ``u_fb`` per axis, DC excluded.

    ``u_fb`` is ``(n,)`` or ``(n, n_axes)``; returns shape ``()`` or ``(n_axes,)``; NaN for an axis
    with no variation or with a non-finite sample (no peak to find). ``axis=1`` takes a 2-D ``u_fb`` as ``(n_axes, n)``, time
    along the rows (the same numbers, without a transposing copy when it is C-contiguous).

    * DC: the mean is removed before the DFT. On the DFT grid this only zeroes bin 0, so it is the
      same as excluding DC; it matters because the DFT is zero-padded (below) and a mean would
      otherwise leak into the interpolated bins next to 0 Hz and win the arg-max.
    * No linear detrend by default: the slow, ramp-like part of the feedback is exactly what the
      ILC has to learn, and removing a line would move the peak. ``detrend="linear"`` is available
      for signals that drift.
    * Zero-padding to ``pad_factor·n`` points interpolates the DTFT between the DFT bins: on a
      30 s pass the bins are 2π/30 ≈ 0.21 rad/s apart, too coarse when the peak sits at a few tenths
      of a rad/s (T_L = x*/ω would be quantised by tens of percent).
    * ``refine=True`` places the peak between the bins by the parabola through the magnitudes of
      the highest bin and its two neighbours (the vertex, at most half a bin away): about as fine as
      4x padding for a fraction of the transform's cost (the trial-to-trial environments' choice,
      with ``pad_factor=2``).
    * ``single=True`` runs the transform in single precision: half the cost, and ample for a peak's
      position (not for the spectrum's small values).
    """
    dt = check_dt(dt)
    check_choice(detrend, "detrend", ("constant", "linear"))
    pad_factor = check_int(pad_factor, "pad_factor", low=1)
    refine = bool(refine)
    if isinstance(axis, bool) or axis not in (0, 1):
        raise ValueError(f"axis must be 0 (time along the columns) or 1 (along the rows), got {axis!r}")
    if axis == 1:
        if np.ndim(u_fb) != 2:
            raise ValueError(f"u_fb must have shape (n_axes, n) with axis=1, got {np.shape(u_fb)}")
        u_fb = np.asarray(u_fb).T
    x, shape = as_columns(u_fb, "u_fb")
    n = x.shape[0]
    if n < 3:
        raise ValueError(f"u_fb needs at least 3 samples for a spectral peak, got {n}")
    # time along contiguous rows (a copy): the reductions below are 10x cheaper
    rows = np.array(x.T, order="C", dtype=np.float32 if single else np.float64)
    broken = ~np.isfinite(rows).all(axis=1)  # NaN/inf spoil the whole spectrum: no peak to report
    if broken.any():
        rows[broken] = 0.0
    if detrend == "constant":
        rows -= rows.mean(axis=1, keepdims=True)
    else:
        rows = scipy.signal.detrend(rows, axis=1, type=detrend)
    nfft = _smooth_length(pad_factor * n)
    spectrum = scipy.fft.rfft(rows, n=nfft, axis=1)
    power = spectrum.real**2 + spectrum.imag**2  # |X|²: the same arg-max as |X|, without the square roots
    power[:, 0] = 0.0  # DC is zero after detrending up to rounding; never let it win
    best = np.argmax(power, axis=1)
    position = best.astype(float)
    if refine:
        k = np.clip(best, 1, power.shape[1] - 2)
        r = np.arange(power.shape[0])
        left, mid, right = (np.sqrt(power[r, k + d]) for d in (-1, 0, 1))
        curve = left - 2.0 * mid + right
        with np.errstate(invalid="ignore", divide="ignore"):
            shift = np.where((curve < 0) & (k == best), 0.5 * (left - right) / curve, 0.0)
        position += np.clip(shift, -0.5, 0.5)
    peak = 2.0 * np.pi * (position * (1.0 / (nfft * dt)))  # the bins' frequencies as np.fft.rfftfreq gives them, rad/s
    tol = 1e-12 * np.finfo(rows.dtype).eps / np.finfo(np.float64).eps  # rounding of the transform's precision
    flat = np.sqrt(power[np.arange(power.shape[0]), best]) <= tol * (1.0 + np.abs(rows).max(axis=1)) * n
    peak = np.where(flat | broken, np.nan, peak)
    return peak.reshape(shape[1:]) if len(shape) > 1 else peak.reshape(())


def omega_c_from_feedback(
    u_fb: ArrayLike, dt: float = 0.01, margin: float = DEFAULT_MARGIN, **kwargs: Any
) -> np.ndarray:
    """ω_c' = margin × the DFT peak of u_fb (rad/s, per axis): "a little bit higher" (Sec. 3).

    ``margin`` must be >= 1 (see :data:`DEFAULT_MARGIN` for the default's reasoning); keyword
    arguments go to :func:`dominant_frequency`. Feed the result to :func:`t_l_from_bandwidth`.
    """
    margin = float(check_real(margin, "margin", low=1.0))
    return margin * dominant_frequency(u_fb, dt, **kwargs)


def gamma_optimal(G_c_value: ArrayLike, H_value: ArrayLike = 1.0) -> np.ndarray:
    """γ = cos θ / (H A), eq. (16) (eq. (17) at ω = ω_c), with G_c(jω) = A e^{jθ}.

    It minimises ρ² = 1 - 2γHA cos θ + γ²H²A² (eq. (15)). Negative where cos θ < 0 (the paper notes
    γ "may be negative at certain frequency range"). Broadcasts; raises if H·A is zero.
    """
    g = np.asarray(G_c_value, dtype=complex)
    h = np.asarray(H_value, dtype=float)
    scale = h * np.abs(g)
    if np.any(scale == 0) or not np.all(np.isfinite(scale)):
        raise ValueError("H_value·|G_c_value| must be finite and nonzero for eq. (16)")
    return np.cos(np.angle(g)) / scale


def gamma_bound() -> float:
    """The paper's upper bound on the learning gain, γ <= √2 (eq. (18)).

    Eq. (16) with H(ω_d, T_L) = √2/2 (eq. (12)) and G_c(jω_d) ≈ 1: a rule of thumb for a loop that
    tracks at ω_d, not a hard bound (the derivation is in the ILC guide of the documentation).
    """
    return math.sqrt(2.0)


def speed_limit(G_c_value: ArrayLike) -> np.ndarray:
    """ρ* = |sin θ(ω)|, eq. (20): the smallest ρ any γ can reach at ω (eq. (16) put into eq. (15)).

    Substituting γ = cos θ/(H A) into eq. (15) gives ρ² = 1 - cos² θ = sin² θ, whatever H and A:
    only the phase of G_c limits the speed (valid where the optimal γ is usable, cos θ > 0).
    """
    return np.abs(np.sin(np.angle(np.asarray(G_c_value, dtype=complex))))


@dataclass(frozen=True, eq=False)
class GcEstimate:
    """Non-parametric estimate of G_c(jω) from a pair of trials (see :func:`estimate_G_c`).

    Attributes:
        omega: (n_freq,) frequencies in rad/s (0 to the Nyquist frequency π/dt).
        value: (n_freq, n_axes) complex estimate; NaN where the excitation was too weak or the
            coherence too low to trust.
        coherence: (n_freq, n_axes) magnitude-squared coherence of ΔU_ff and -ΔU_fb over the
            smoothing band (1 = perfectly linear relation, 0 = unrelated).
    """

    omega: np.ndarray
    value: np.ndarray
    coherence: np.ndarray

    def at(self, omega: ArrayLike) -> np.ndarray:
        """Estimate at the given frequency(ies) (rad/s), interpolated linearly in real and imaginary
        parts between neighbouring valid bins; shape ``omega.shape + (n_axes,)``. NaN outside the
        valid bins and inside masked gaps (wider than one bin)."""
        om = np.asarray(omega, dtype=float)
        out = np.full(om.shape + (self.value.shape[1],), np.nan, dtype=complex)
        step = self.omega[1] - self.omega[0] if self.omega.size > 1 else np.inf
        for j in range(self.value.shape[1]):
            ok = np.isfinite(self.value[:, j])
            if not ok.any():
                continue
            w, v = self.omega[ok], self.value[ok, j]
            est = np.interp(om, w, v.real) + 1j * np.interp(om, w, v.imag)
            # only between valid bins at most one masked bin apart: never bridge a masked band
            right = np.clip(np.searchsorted(w, om), 1, max(w.size - 1, 1))
            gap = w[right] - w[right - 1] if w.size > 1 else np.zeros_like(om)
            exact = np.isclose(om[..., None], w).any(axis=-1)
            inside = (om >= w[0]) & (om <= w[-1]) & ((gap <= 2.0 * step * (1 + 1e-9)) | exact)
            out[..., j] = np.where(inside, est, np.nan)
        return out


def estimate_G_c(
    u_ff_a: ArrayLike,
    u_fb_a: ArrayLike,
    u_ff_b: ArrayLike,
    u_fb_b: ArrayLike,
    dt: float = 0.01,
    *,
    smooth_bins: int = 3,
    rel_threshold: float = 0.05,
    min_coherence: float = 0.9,
    difference: bool = True,
) -> GcEstimate:
    """Estimate G_c(jω) from two trials a, b that differ in their feedforward.

    By eq. (9), U_fb = -G_c U_ff + G_c Y_d/G; the second term is the same in both trials (same
    y_d, repeating disturbances), so ΔU_fb = -G_c ΔU_ff with Δ = b - a, and the estimate is the DFT
    ratio -ΔU_fb/ΔU_ff, computed as cross-spectrum over auto-spectrum (H1) with both spectra averaged
    over ``smooth_bins`` neighbouring bins (odd; 1 = plain ratio). The averaging steadies the ratio
    against noise and gives a coherence from a single pair of trials, but biases it where G_c or the
    excitation changes quickly across the bins, so keep it narrow (bins are 2π/T apart: 0.21 rad/s
    on a 30 s pass).

    ``difference=True`` (default) takes the first difference of both Δ signals before the DFT: the
    same filter 1 - z⁻¹ on both sides leaves the ratio unchanged but makes a step-like feedforward
    change start and end near zero, so the DFT's periodic extension adds no jump. The DC bin then
    compares the end values of the two Δ signals.

    Bins are masked (NaN) where the smoothed |ΔU_ff| (after differencing, if on) is below
    ``rel_threshold`` times its maximum (not excited), where the coherence is below
    ``min_coherence``, or where fewer than ``smooth_bins`` consecutive bins pass both tests.

    Inputs are ``(n,)`` or ``(n, n_axes)``; the result's ``value`` is always ``(n_freq, n_axes)``.

    The DFT treats each pass as one period of a periodic signal, so the estimate holds only when
    the pass is long against the loop's settling time (the response to the feedforward change must
    die out within it). The mask cannot see a pass that is too short: the error is smooth across
    bins, which stay coherent. For example, for an integrator with a 0.1 s lag under PI (kp = 2,
    ki = 1; it settles in about 5 s), on a 6 s pass after an advanced LSI² update, 300 of the 301
    bins pass the mask, and their median error is four times |G_c|. For short passes, use
    :func:`identify_impulse_response` (time domain, from rest).
    """
    dt = check_dt(dt)
    smooth_bins = check_int(smooth_bins, "smooth_bins", low=1)
    if smooth_bins % 2 == 0:
        raise ValueError(f"smooth_bins must be an odd integer in [1, inf), got {smooth_bins}")
    rel_threshold = float(check_real(rel_threshold, "rel_threshold", low=0.0, high=1.0))
    min_coherence = float(check_real(min_coherence, "min_coherence", low=0.0, high=1.0))
    ffa, shape = as_columns(u_ff_a, "u_ff_a")
    arrays = [as_columns(v, name) for v, name in ((u_fb_a, "u_fb_a"), (u_ff_b, "u_ff_b"), (u_fb_b, "u_fb_b"))]
    if any(s != shape for _, s in arrays):
        raise ValueError(f"all four signals must have the same shape, got {[shape] + [s for _, s in arrays]}")
    fba, ffb, fbb = (a for a, _ in arrays)
    d_ff, d_fb = ffb - ffa, fbb - fba
    if difference:
        d_ff = np.diff(d_ff, axis=0, prepend=0.0)  # trials start from rest: zero before k = 0
        d_fb = np.diff(d_fb, axis=0, prepend=0.0)
    X = np.fft.rfft(d_ff, axis=0)
    Y = -np.fft.rfft(d_fb, axis=0)

    def smooth(z: np.ndarray) -> np.ndarray:
        return scipy.ndimage.uniform_filter1d(z, smooth_bins, axis=0, mode="nearest")

    sxy = smooth((Y * np.conj(X)).real) + 1j * smooth((Y * np.conj(X)).imag)
    sxx = np.maximum(smooth(np.abs(X) ** 2), 0.0)  # running sums can dip below 0 by rounding
    syy = np.maximum(smooth(np.abs(Y) ** 2), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        value = sxy / sxx
        coherence = np.abs(sxy) ** 2 / (sxx * syy)
    coherence = np.nan_to_num(coherence, nan=0.0)
    valid = (np.sqrt(sxx) > rel_threshold * np.sqrt(sxx.max(axis=0, keepdims=True))) & (coherence >= min_coherence)
    if smooth_bins > 1:
        # a coherence from a few bins is biased high: pure noise passes the threshold now and then.
        # Keep only runs of at least smooth_bins valid bins, which isolated chance passes are not.
        structure = np.ones((smooth_bins, 1), dtype=bool)
        valid = scipy.ndimage.binary_opening(valid, structure=structure)
    value = np.where(valid, value, np.nan + 0j)
    omega = 2.0 * np.pi * np.fft.rfftfreq(ffa.shape[0], dt)
    return GcEstimate(omega=omega, value=value, coherence=coherence)


@dataclass(frozen=True, eq=False)
class ImpulseModel:
    """Causal FIR model of G_c per axis: the lifted (lower-triangular Toeplitz) map u_ff -> -u_fb.

    Attributes:
        impulse: (L, n_axes) impulse response samples g[0..L-1] (dimensionless per sample: u_fb and
            u_ff share their unit), so that -Δu_fb[k] ≈ Σ_m g[m] Δu_ff[k-m].
        dt: sampling period in seconds.
    """

    impulse: np.ndarray
    dt: float = 0.01

    def __post_init__(self) -> None:
        impulse = np.asarray(self.impulse, dtype=float)
        if impulse.ndim != 2 or impulse.shape[0] == 0 or impulse.shape[1] == 0:
            raise ValueError(f"impulse must have shape (L, n_axes) with L, n_axes >= 1, got {impulse.shape}")
        if not np.all(np.isfinite(impulse)):
            raise ValueError("impulse must be finite")
        object.__setattr__(self, "impulse", impulse)
        object.__setattr__(self, "dt", check_dt(self.dt))

    @property
    def n_axes(self) -> int:
        return int(self.impulse.shape[1])

    def apply(self, u: np.ndarray, j: int) -> np.ndarray:
        """G u on axis j: causal convolution from rest, truncated to len(u) (the lifted matrix times u)."""
        return scipy.signal.oaconvolve(u, self.impulse[:, j])[: u.shape[0]]

    def apply_adjoint(self, v: np.ndarray, j: int) -> np.ndarray:
        """Gᵀ v on axis j: the same filter run backwards in time (anti-causal correlation)."""
        return self.apply(v[::-1], j)[::-1]

    def response(self, omega: ArrayLike) -> np.ndarray:
        """Frequency response Σ_m g[m] e^{-jωm dt}, shape ``omega.shape + (n_axes,)``."""
        om = np.asarray(omega, dtype=float)
        k = np.arange(self.impulse.shape[0]) * self.dt
        return np.exp(-1j * om[..., None] * k) @ self.impulse


def identify_impulse_response(
    u_ff_a: ArrayLike,
    u_fb_a: ArrayLike,
    u_ff_b: ArrayLike,
    u_fb_b: ArrayLike,
    dt: float = 0.01,
    *,
    length: float = 5.0,
    ridge: float = 1e-6,
) -> ImpulseModel:
    """Fit a causal FIR model of G_c, ``length`` seconds long, from two trials (eq. (9) in time).

    With Δ = b - a, eq. (9) says -Δu_fb = G_c Δu_ff; from rest this is an exact causal convolution
    on the recorded window (no leakage, unlike the DFT ratio of :func:`estimate_G_c`). The taps
    solve the ridge-regularised least squares (XᵀX + λI) g = Xᵀ(-Δu_fb), X the delay matrix of Δu_ff,
    λ = ``ridge`` · trace(XᵀX)/L: the smooth feedforward changes an ILC makes excite high
    frequencies weakly, and the ridge keeps those directions from being fitted to noise. ``length``
    should cover the loop's settling time; the fit is only as good as the excitation in Δu_ff.
    """
    dt = check_dt(dt)
    ridge = float(check_real(ridge, "ridge", low=0.0))
    ffa, shape = as_columns(u_ff_a, "u_ff_a")
    arrays = [as_columns(v, name) for v, name in ((u_fb_a, "u_fb_a"), (u_ff_b, "u_ff_b"), (u_fb_b, "u_fb_b"))]
    if any(s != shape for _, s in arrays):
        raise ValueError(f"all four signals must have the same shape, got {[shape] + [s for _, s in arrays]}")
    fba, ffb, fbb = (a for a, _ in arrays)
    n = ffa.shape[0]
    taps = int(np.rint(float(check_real(length, "length", low=0.0, low_open=True)) / dt))
    if not 1 <= taps <= n:
        raise ValueError(f"length must be in [dt, n·dt] = [{dt:g}, {n * dt:g}] s, got {length!r}")
    d_ff, target = ffb - ffa, -(fbb - fba)
    impulse = np.zeros((taps, ffa.shape[1]))
    for j in range(ffa.shape[1]):
        if not np.any(d_ff[:, j]):
            raise ValueError(f"axis {j}: the two trials have the same feedforward; nothing to identify")
        X = scipy.linalg.toeplitz(d_ff[:, j], np.zeros(taps))
        gram = X.T @ X
        lam = ridge * np.trace(gram) / taps
        impulse[:, j] = scipy.linalg.solve(gram + lam * np.eye(taps), X.T @ target[:, j], assume_a="pos")
    return ImpulseModel(impulse=impulse, dt=dt)
