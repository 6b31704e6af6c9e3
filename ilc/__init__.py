"""Plant-agnostic iterative learning control after Chen & Moore's LSI²-ILC (pure numpy/scipy).

The feedforward of the next trial is built from the last trial's feedback through a local
symmetrical double integration (eq. (1)/(4)), ``u_ff' = u_ff + γ·advance(LSI²(u_fb))``; this package
holds the pieces to run, analyse and tune that on any plant given as a "run one trial" callable.

The modules:
    filters    eq. (4) ``lsi2``, the paper's ``boxcar_filtfilt``, ``local_integration``, ``advance``,
               the responses ``H`` (eq. (8)), ``H_single`` (Remark 3.1) and their exact discrete forms.
    laws       update laws as frozen value types: ``LSI2``, ``PType`` (eq. (3)), ``SingleIntegration``,
               ``QFilteredPType``, and ``NormOptimal`` on a lifted model identified from two trials.
    design     eq. (6) ``convergence_rate``, eq. (12)-(14) T_L design, the DFT-based ω_c' procedure,
               eq. (16)-(18) γ design, eq. (20) ``speed_limit``; G_c from recorded trials as a DFT
               ratio (``estimate_G_c``) or a causal FIR model (``identify_impulse_response``).
    constraints  constrained learning: ``Bounds`` (or any projector) and ``Constrained(law, ...)``,
               whose update stays feasible and may skip masked (saturated) samples.
    settings   ``Settings``: one update's (γ, T_L, advance, filter, passes, edge), per axis.
    history    ``IterationRecord`` (one trial) and ``History`` (a run's records).
    schedules  the ``Schedule`` rules: ``ConstantRule``, ``PaperRule``, ``AdaptiveRule``, ``DesignRule``.
    driver     the one learning step ``Learner.step(history, trial, settings)`` (law, constraint,
               mask, ``Divergence`` rule) and ``run(trial, schedule, iterations, ...) -> History``.
    metrics    σ / RMS / max|e| per pass; AUC, iterations-to-half, divergence per learning curve:
               the one definition the evaluation, benchmark and sweeps use too.

Conventions: time on axis 0, signals ``(n,)`` or ``(n, n_axes)``; ``dt`` in seconds (default 0.01);
per-axis parameters are a scalar or one value per axis; T_L (``t_l``) in seconds, M and advance in
samples (``samples``, ``boxcar_length`` and ``boxcar_t_l`` convert). Nothing here knows about vehicles.

Not here: plant models (the package only sees trials), multi-axis coupling in the laws (each axis is
learned on its own, as in the paper), and an H∞/μ-synthesis Q-filter design.
"""

from .design import (
    GcEstimate,
    ImpulseModel,
    convergence_rate,
    dominant_frequency,
    estimate_G_c,
    gamma_bound,
    gamma_optimal,
    identify_impulse_response,
    lsi2_bandwidth_root,
    omega_c_from_feedback,
    speed_limit,
    t_l_from_bandwidth,
)
from .constraints import Bounds, Constrained
from .driver import Divergence, Learner, TrialFunction, next_feedforwards, run
from .filters import (
    H,
    H_single,
    advance,
    boxcar_filtfilt,
    boxcar_length,
    boxcar_t_l,
    samples,
    boxcar_response,
    frequency_response,
    local_integration,
    lsi2,
    lsi2_kernel,
    lsi2_response,
)
from .laws import LSI2, Law, NormOptimal, PType, QFilteredPType, SingleIntegration
from .metrics import (
    LearningCurveMetrics,
    PassMetrics,
    auc,
    iterations_to_half,
    learning_curve_metrics,
    max_abs,
    mean_ci,
    normalised_curve,
    pass_metrics,
    rms,
    sigma,
)
from .history import History, IterationRecord
from .schedules import AdaptiveRule, ConstantRule, DesignRule, PaperRule, Schedule
from .settings import Settings

__all__ = [
    # filters
    "lsi2",
    "local_integration",
    "boxcar_filtfilt",
    "boxcar_length",
    "boxcar_t_l",
    "samples",
    "advance",
    "H",
    "H_single",
    "lsi2_kernel",
    "boxcar_response",
    "lsi2_response",
    "frequency_response",
    # laws
    "Law",
    "LSI2",
    "PType",
    "SingleIntegration",
    "QFilteredPType",
    "NormOptimal",
    # design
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
    # schedules
    "Settings",
    "Schedule",
    "ConstantRule",
    "PaperRule",
    "AdaptiveRule",
    "DesignRule",
    # constraints
    "Bounds",
    "Constrained",
    # driver
    "run",
    "next_feedforwards",
    "History",
    "IterationRecord",
    "Learner",
    "Divergence",
    "TrialFunction",
    # metrics
    "PassMetrics",
    "pass_metrics",
    "sigma",
    "rms",
    "max_abs",
    "LearningCurveMetrics",
    "learning_curve_metrics",
    "normalised_curve",
    "auc",
    "iterations_to_half",
    "mean_ci",
]
